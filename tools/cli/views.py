"""``formation plot | animate | export``: seeing a run folder (the ``[viz]`` extra)."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from pathlib import Path

from formation.tools.cli.main import UsageError, run_dir

VIZ = ("matplotlib", "imageio", "mcap")


@contextlib.contextmanager
def needs_viz(what: str) -> Iterator[None]:
    """Imports inside fail as one line naming the extra to install, not a traceback."""
    try:
        yield
    except ModuleNotFoundError as exc:
        if (exc.name or "").split(".")[0] not in VIZ:
            raise
        raise UsageError(f"{what} needs the viz extra ({exc.name} is not installed): "
                         "pip install 'formation[viz]'") from None


@contextlib.contextmanager
def trace_errors(what: str) -> Iterator[None]:
    """A run folder whose trace cannot be read, as one line."""
    from formation.tools.view.tracefile import TraceError

    try:
        yield
    except TraceError as exc:
        raise UsageError(f"{what}: {exc}") from None


def cmd_plot(args: argparse.Namespace) -> int:
    folder = Path(args.run)
    if not (folder / "trace.jsonl").is_file() or not (folder / "summary.json").is_file():
        raise UsageError(f"formation plot: {folder} holds no summary.json and trace.jsonl")
    with needs_viz("formation plot"):
        from formation.tools.view.plot import plot_run
    path = plot_run(folder, Path(args.out) if args.out else None)
    print(f"wrote {path}")
    return 0


def cmd_animate(args: argparse.Namespace) -> int:
    folder = run_dir("animate", args.run)
    with needs_viz("formation animate"):
        from formation.tools.view.animate import SUFFIXES, animate, video_support

    out = Path(args.out) if args.out else folder / "run.gif"
    if out.suffix.lower() not in SUFFIXES:
        raise UsageError(f"formation animate: --out {out}: write a .gif or an .mp4")
    if out.suffix.lower() == ".mp4" and not video_support():
        raise UsageError("formation animate: .mp4 needs imageio-ffmpeg: pip install 'formation[video]' "
                         "(or write a .gif)")
    if not 0 < args.fps <= 60:
        raise UsageError(f"formation animate: --fps must be in (0, 60], got {args.fps:g}")
    if not 0 < args.speed <= 1000:
        raise UsageError(f"formation animate: --speed must be in (0, 1000], got {args.speed:g}")
    with trace_errors("formation animate"):
        r = animate(folder, out, fps=args.fps, speed=args.speed, progress=not args.quiet)
    print(f"wrote {r.path}: {r.frames} frames at {args.fps:g} fps, {r.size / 1e6:.2f} MB, in {r.seconds:.1f} s")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    folder = run_dir("export", args.run)
    with needs_viz("formation export"):
        from formation.tools.view.export import export_mcap
    out = Path(args.mcap) if args.mcap else folder / "run.mcap"
    with trace_errors("formation export"):
        r = export_mcap(folder, out)
    print(f"wrote {r.path}: {sum(r.messages.values())} messages on {sum(1 for v in r.messages.values() if v)} "
          f"channels, {r.size / 1e6:.2f} MB")
    return 0


def register(sub) -> None:
    pl = sub.add_parser("plot", help="draw a run like the paper's Fig. 3 (viz extra)")
    pl.add_argument("run", help="run folder")
    pl.add_argument("--out", default=None, help="PNG file (default RUN/snapshots.png)")
    pl.set_defaults(func=cmd_plot)
    an = sub.add_parser("animate", help="render a run as a GIF, or an MP4 with the video extra (viz extra)")
    an.add_argument("run", help="run folder")
    an.add_argument("--out", default=None, help="FILE.gif or FILE.mp4 (default RUN/run.gif)")
    an.add_argument("--fps", type=float, default=10.0, help="frames per second of the animation (default 10)")
    an.add_argument("--speed", type=float, default=4.0, help="sim seconds per animation second (default 4)")
    an.add_argument("--quiet", action="store_true", help="no progress bar")
    an.set_defaults(func=cmd_animate)
    ex = sub.add_parser("export", help="write a run as an MCAP recording for Foxglove (viz extra)")
    ex.add_argument("run", help="run folder")
    ex.add_argument("--mcap", default=None, help="FILE.mcap (default RUN/run.mcap)")
    ex.set_defaults(func=cmd_export)
