"""trace.jsonl and summary.json (docs/design.md, "Running").

JSON is written with msgspec: floats by their shortest repr, so the same run gives the
same bytes.  Poses are rounded to 10 micrometres / microradians to keep traces small."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import msgspec

_enc = msgspec.json.Encoder()


class TraceWriter:
    def __init__(self, path: Path, header: dict[str, Any]) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(path, "wb", buffering=1 << 20)
        self.write({"type": "header", **header})

    def write(self, record: dict[str, Any]) -> None:
        self._f.write(_enc.encode(record))
        self._f.write(b"\n")

    def frame(self, t: float, poses: list[list[float]]) -> None:
        rt, rp = rounded_frame(t, poses)
        self.write({"type": "frame", "t": rt, "poses": rp})

    def event(self, t: float, robot: int | None, kind: str, **data: Any) -> None:
        self.write({"type": "event", "t": round(t, 6), "robot": robot, "kind": kind, **data})

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


def rounded_frame(t: float, poses: list[list[float]]) -> tuple[float, list[list[float]]]:
    """A frame's time and poses as the trace records them."""
    return round(t, 6), [[round(x, 5), round(y, 5), round(th, 6)] for x, y, th in poses]


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=1) + "\n")
    tmp.replace(path)
