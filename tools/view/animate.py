"""A run as an animation: ``formation animate RUN_DIR --out run.gif`` (or ``.mp4``).

Above: the robots as discs with a heading tick and their ids, their trails, the radio
links (the header's radio_range between true positions, less links cut by a partition
fault or to a robot that is down), the formation's target points (tools/view/tracefile.py)
framed in the colour of the robot holding each role, surplus robots (no role) hollow,
and for a path-following run its reference path.
Below: every robot's z_i of eq. 11 ("estimate" events) against the switching threshold.

One figure is drawn and its artists are updated per frame (Agg).  A GIF is quantised to
one small palette for the whole animation, which keeps it small; an MP4 needs the
``video`` extra (imageio-ffmpeg).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import NamedTuple

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import EllipseCollection, LineCollection  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from PIL import Image  # noqa: E402

from formation.tools.launch.run import Progress  # noqa: E402
from formation.tools.view.plot import MAX_LABELS, robot_colours, view_bounds  # noqa: E402
from formation.tools.view.tracefile import Timeline, read_trace  # noqa: E402

SUFFIXES = (".gif", ".mp4")
TRAIL = 4.0           # s of trail behind each robot
PALETTE = 48          # colours of a GIF
WIDTH = 6.0           # inches; x 80 dpi = 480 px
DPI = 80


class Rendered(NamedTuple):
    path: Path
    frames: int
    seconds: float        # wall time of the rendering
    size: int             # bytes written


def frame_times(duration: float, fps: float, speed: float) -> np.ndarray:
    """Sim times of the frames: every speed/fps s of sim time from 0, and the end."""
    step = speed / fps
    n = math.ceil(duration / step - 1e-9) + 1
    return np.minimum(np.arange(n) * step, duration)


def video_support() -> bool:
    """Can this installation write .mp4 (imageio-ffmpeg, the ``video`` extra)?"""
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return False
    return True


class _Figure:
    """The figure and the artists that move."""

    def __init__(self, tl: Timeline) -> None:
        tr = tl.tr
        self.tl = tl
        n = self.n = tl.n
        self.diam = float(tr.header.get("diameter", 0.12))
        self.colours = robot_colours(n)
        self.grey = np.array([0.55, 0.55, 0.55, 1.0])
        self.has_points = [bool(f.get("points")) for f in tr.header.get("formations") or []]
        pts = [tr.poses[:, :, :2].reshape(-1, 2)] + [tl.targets_of(k)[1] for k in range(len(tl.names))]
        lo, hi = view_bounds(np.concatenate(pts), self.diam)
        fig, ax, strip = self.fig, self.ax, self.strip = _layout(lo, hi)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x (m)", fontsize=7, labelpad=1)
        ax.set_ylabel("y (m)", fontsize=7, labelpad=1)
        path = (tr.header.get("path") or {}).get("points")
        if path:      # path following (Section V): the reference path
            ax.plot(*np.asarray(path, float).T, color="0.8", lw=1.0, zorder=0)
        self.title = fig.text(0.5, 1.0 - 0.08 / fig.get_figheight(), "", fontsize=9, ha="center", va="top")
        self.links = ax.add_collection(LineCollection([], colors=[(0.6, 0.75, 0.9, 1.0)], linewidths=0.7, zorder=1))
        self.trails = ax.add_collection(LineCollection([], colors=self.colours, linewidths=0.8, alpha=0.5, zorder=2))
        fig.canvas.draw()       # the axes' size in pixels fixes the marker size of the targets
        x0, x1 = ax.get_xlim()
        px = ax.get_window_extent().width / (x1 - x0)              # pixels per metre
        side = 1.5 * self.diam * px * 72.0 / DPI                   # points
        self.targets = ax.scatter([], [], s=side * side, marker="s", facecolors="none", linewidths=1.1, zorder=4)
        self.discs = ax.add_collection(EllipseCollection(
            np.full(n, self.diam), np.full(n, self.diam), np.zeros(n), units="xy", offsets=np.zeros((n, 2)),
            offset_transform=ax.transData, facecolors=self.colours, edgecolors="k", linewidths=0.6, zorder=3))
        self.heads = ax.add_collection(LineCollection([], colors="k", linewidths=1.0, zorder=4))
        self.labels = [ax.text(0, 0, f"{i}", fontsize=6, zorder=5) for i in range(n)] if n <= MAX_LABELS else []
        ax.legend(handles=[
            Line2D([], [], marker="s", ls="", mfc="none", mec="k", label="target (edge: its robot)"),
            Line2D([], [], marker="o", ls="", mfc="none", mec=self.grey, label="surplus robot"),
            Line2D([], [], color=(0.6, 0.75, 0.9), label="radio link")],
            loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=3, fontsize=6, frameon=False, handlelength=1.2)
        # the strip: z_i of eq. 11 against the threshold
        t_end = float(tr.times[-1])
        zs = [z for _, z in tl.estimates.values()]
        z_lo = min([-0.05] + [min(z) for z in zs if z])
        z_hi = max([1.05] + [max(z) for z in zs if z])
        strip.set_xlim(0.0, t_end)
        strip.set_ylim(z_lo, z_hi)
        strip.tick_params(labelsize=7)
        strip.set_xlabel("t (s)", fontsize=7, labelpad=1)
        strip.set_ylabel("$z_i$ (eq. 11)", fontsize=7, labelpad=1)
        if tl.threshold is not None:
            strip.axhline(tl.threshold, color="k", ls="--", lw=0.8)
            strip.text(0.01 * t_end, tl.threshold, f"threshold {tl.threshold:g}", fontsize=6, va="bottom")
        for at in tl.switched:
            if at is not None:
                strip.axvline(at, color="0.7", lw=0.6, ls=":")
        if not zs:
            strip.text(0.5 * t_end, 0.5, "no estimate events in this trace", fontsize=7, ha="center", color="0.4")
        self.z_lines = {r: strip.plot([], [], lw=0.9, color=self.colours[r % n])[0] for r in sorted(tl.estimates)}
        self.z_data = {r: (np.asarray(ts), np.asarray(z)) for r, (ts, z) in tl.estimates.items()}
        self.cursor = strip.axvline(0.0, color="k", lw=0.8)

    def draw(self, t: float) -> np.ndarray:
        """Move the artists to time t, render, and return the RGB image."""
        tl, n, d = self.tl, self.n, self.diam
        sc = tl.at(t)
        pose = tl.tr.poses[sc.frame]
        xy = pose[:, :2]
        f0 = tl.frame_at(t - TRAIL)
        self.trails.set_segments([tl.tr.poses[f0: sc.frame + 1, i, :2] for i in range(n)])
        self.links.set_segments([xy[[a, b]] for a, b in sc.links.tolist()])
        surplus = np.array([i in sc.roles and sc.roles[i] is None for i in range(n)])
        dead = ~np.asarray(sc.alive)
        face = self.colours.copy()
        face[surplus] = (1.0, 1.0, 1.0, 0.0)
        face[dead] = self.grey
        edge = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (n, 1))
        edge[surplus] = self.grey
        self.discs.set_offsets(xy)
        self.discs.set_facecolors(face)
        self.discs.set_edgecolors(edge)
        tip = xy + 0.75 * d * np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])
        self.heads.set_segments(np.stack([xy, tip], 1))
        for i, lab in enumerate(self.labels):
            lab.set_position((xy[i, 0] + 0.55 * d, xy[i, 1] + 0.55 * d))
            lab.set_color("0.5" if surplus[i] or dead[i] else "k")
        owner = {r: i for i, r in sc.roles.items() if r is not None}
        self.targets.set_offsets(sc.targets if len(sc.targets) else np.zeros((0, 2)))
        self.targets.set_edgecolors([self.colours[owner[r]] if r in owner else "k" for r in range(len(sc.targets))])
        name = tl.names[sc.epoch]
        agreeing = sc.epoch < len(self.has_points) and self.has_points[sc.epoch] and not len(sc.targets)
        state = "all formations completed" if sc.completed else \
            f"formation {sc.epoch + 1}/{len(tl.names)}" + (", agreeing on its placement" if agreeing else "")
        self.title.set_text(f"{name}   t = {t:5.1f} s   ({state})")
        for r, line in self.z_lines.items():
            ts, z = self.z_data[r]
            k = int(np.searchsorted(ts, t, side="right"))
            line.set_data(ts[:k], z[:k])
        self.cursor.set_xdata([t, t])
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[:, :, :3].copy()

    def close(self) -> None:
        plt.close(self.fig)


def _layout(lo: np.ndarray, hi: np.ndarray):
    """A figure whose map axes have the aspect of the view (1 m = 1 m), with the z strip
    below; its size in pixels a multiple of 16 (as H.264 wants)."""
    left, right, map_w = 0.55, 0.2, WIDTH - 0.75          # inches
    span = hi - lo
    map_h = min(max(map_w * span[1] / span[0], 2.0), 1.3 * map_w)
    top, gap, strip_h, bottom = 0.45, 0.45, 1.05, 0.4
    height = math.ceil((top + map_h + gap + strip_h + bottom) * DPI / 16) * 16 / DPI
    fig = plt.figure(figsize=(WIDTH, height), dpi=DPI)
    ax = fig.add_axes((left / WIDTH, (bottom + strip_h + gap) / height, map_w / WIDTH, map_h / height))
    ax.set_aspect("equal", adjustable="box")
    strip = fig.add_axes((left / WIDTH, bottom / height, (WIDTH - left - right) / WIDTH, strip_h / height))
    return fig, ax, strip


def animate(run_dir: Path, out: Path, fps: float = 10.0, speed: float = 4.0, progress: bool = False) -> Rendered:
    """Render the run in ``run_dir`` (its trace.jsonl) to ``out`` (.gif or .mp4)."""
    out = Path(out)
    if out.suffix.lower() not in SUFFIXES:
        raise ValueError(f"cannot write {out.suffix or 'a file without suffix'}: use .gif or .mp4")
    wall0 = time.perf_counter()
    tl = Timeline(read_trace(Path(run_dir) / "trace.jsonl"))
    times = frame_times(float(tl.tr.times[-1]), fps, speed)
    fig = _Figure(tl)
    bar = Progress(progress)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        frames = (fig.draw(float(t)) for t in times)
        shown = _counted(frames, len(times), bar, out.name)
        if out.suffix.lower() == ".gif":
            _write_gif(out, fig, times, shown, fps)
        else:
            _write_mp4(out, shown, fps)
    finally:
        fig.close()
    return Rendered(out, len(times), time.perf_counter() - wall0, out.stat().st_size)


def _counted(frames, total: int, bar: Progress, name: str):
    """The frames, with a progress bar on stderr as they are rendered."""
    width = 30
    for j, img in enumerate(frames, 1):
        filled = width * j // total
        bar.show(f"{name} [{'#' * filled}{'.' * (width - filled)}] {j}/{total} frames", final=j == total)
        yield img


def _palette(fig: _Figure, times: np.ndarray) -> Image.Image:
    """One palette for every frame: the colours drawn most often at the start, middle and
    end (white, black, the robots' colours, ...), exact — a flat-coloured plot needs few."""
    probe = np.concatenate([fig.draw(float(t)) for t in (times[0], times[len(times) // 2], times[-1])])
    colours, counts = np.unique(probe.reshape(-1, 3), axis=0, return_counts=True)
    top = colours[np.argsort(-counts, kind="stable")[:PALETTE]]
    pal = Image.new("P", (1, 1))
    pal.putpalette(top.astype(np.uint8).tobytes() + bytes(3 * (256 - len(top))))
    return pal


def _write_gif(out: Path, fig: _Figure, times: np.ndarray, frames, fps: float) -> None:
    palette = _palette(fig, times)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    ms = 1000.0 / fps
    durations = [ms] * len(images)
    durations[-1] = max(ms, 1500.0)       # hold the end a moment before the loop starts again
    images[0].save(out, save_all=True, append_images=images[1:], duration=durations, loop=0, optimize=False)


def _write_mp4(out: Path, frames, fps: float) -> None:
    import imageio.v2 as imageio

    with imageio.get_writer(out, format="FFMPEG", mode="I", fps=fps, codec="libx264", pixelformat="yuv420p",
                            macro_block_size=16, ffmpeg_log_level="error") as writer:
        for f in frames:
            writer.append_data(f)
