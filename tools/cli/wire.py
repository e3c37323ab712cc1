"""``formation wire [--out PATH]``: docs/wire.md, the page an outside client reads the messages by,
rendered from the message definitions (tools/view/wiredoc.py); printed unless ``--out``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``wire`` to the ``formation`` command's subparsers."""
    w = sub.add_parser("wire", help="the wire format (keys, messages, checks, envelope) as Markdown: docs/wire.md")
    w.add_argument("--out", default=None, metavar="PATH", help="write the page to PATH (default: print it)")
    w.set_defaults(func=cmd_wire)


def cmd_wire(args: argparse.Namespace) -> int:
    from formation.tools.view.wiredoc import render

    page = render()
    if args.out is None:
        sys.stdout.write(page)
        return 0
    out = Path(args.out)
    out.write_text(page, encoding="utf-8")
    print(f"wrote {out}")
    return 0
