"""Seeing a run: tools/view/animate.py (GIF/MP4), tools/view/export.py (MCAP for Foxglove), run --record."""

from __future__ import annotations

import json
import math
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from jsonschema import Draft202012Validator
from mcap.reader import make_reader

from formation.tools.cli.main import main
from formation.tools.view import animate as animate_mod
from formation.tools.view.animate import frame_times
from formation.tools.view.tracefile import Timeline, read_trace

SMALL = """
name = "seeing"
seed = 3
duration = 120.0
[robots]
count = 3
start = [[0.0, 0.0, 0.0], [0.3, 0.0, 1.57], [0.15, 0.3, 3.14]]
[[formations]]
name = "triangle"
points = [[0.0, 0.0], [0.4, 0.0], [0.2, 0.3464]]
[[formations]]
name = "pair"
points = [[0.0, 0.0], [0.4, 0.0]]
"""
FOXGLOVE = {"/tf": "foxglove.FrameTransforms", "/robots": "foxglove.SceneUpdate", "/links": "foxglove.SceneUpdate",
            "/targets": "foxglove.SceneUpdate", "/log": "foxglove.Log", "/events": "formation.Event"}


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("sc") / "seeing.toml"
    p.write_text(SMALL)
    return p


@pytest.fixture(scope="module")
def run_dir(scenario: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real 3-robot run (triangle, then a pair: one robot left over), recorded as MCAP too."""
    out = tmp_path_factory.mktemp("seeing") / "run"
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--record", "mcap"]) == 0
    return out


def _lines(records: list[dict]) -> list[str]:
    return [json.dumps(r) for r in records]


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err
    return err


# ---------------------------------------------------------------------------- the trace
def test_robots_report_their_estimate_at_2_hz_and_the_header_has_the_threshold(run_dir: Path) -> None:
    tr = read_trace(run_dir / "trace.jsonl")
    assert tr.header["threshold"] == 0.1
    tl = Timeline(tr)
    assert sorted(tl.estimates) == [0, 1, 2]
    for ts, zs in tl.estimates.values():
        gaps = np.diff(ts)
        assert abs(float(np.median(gaps)) - 0.5) < 0.02 and gaps.min() > 0.45
        assert zs[0] == 1.0 and min(zs) < 0.2          # z_i starts at w_i(0) = 1 and falls to the threshold


def test_timeline_cuts_links_across_a_partition_and_to_a_robot_that_is_down(tmp_path: Path) -> None:
    header = {"type": "header", "robots": 3, "diameter": 0.12, "radio_range": 1.0, "formations": []}
    frames = [{"type": "frame", "t": t, "poses": [[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.9, 0.0, 0.0]]}
              for t in (0.0, 1.0, 2.0, 3.0, 4.0)]
    events = [{"type": "event", "t": 0.5, "robot": None, "kind": "fault", "fault": "partition",
               "groups": [[0], [1, 2]], "until": 1.5},
              {"type": "event", "t": 2.5, "robot": 2, "kind": "fault", "fault": "robot_down"},
              {"type": "event", "t": 3.5, "robot": 2, "kind": "fault", "fault": "robot_up"}]
    (tmp_path / "trace.jsonl").write_text("\n".join(_lines([header, *frames[:2], events[0], *frames[2:3],
                                                            events[1], frames[3], events[2], frames[4]])) + "\n")
    tl = Timeline(read_trace(tmp_path / "trace.jsonl"))
    links = {t: sorted(map(tuple, tl.at(t).links.tolist())) for t in (0.0, 1.0, 2.0, 3.0, 4.0)}
    assert links == {0.0: [(0, 1), (0, 2), (1, 2)], 1.0: [(1, 2)], 2.0: [(0, 1), (0, 2), (1, 2)],
                     3.0: [(0, 1)], 4.0: [(0, 1), (0, 2), (1, 2)]}
    assert tl.at(3.0).alive == [True, True, False]


# ---------------------------------------------------------------------------- animate
def test_frame_times_cover_the_run_at_speed_over_fps() -> None:
    t = frame_times(10.0, fps=10.0, speed=4.0)
    assert len(t) == 26 and t[0] == 0.0 and t[-1] == 10.0 and np.allclose(np.diff(t), 0.4)
    assert list(frame_times(10.1, fps=1.0, speed=5.0)) == [0.0, 5.0, 10.0, 10.1]


def test_animate_writes_a_gif_with_fps_over_speed_frames_per_sim_second(run_dir: Path, tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sub" / "run.gif"
    assert main(["animate", str(run_dir), "--out", str(out), "--fps", "5", "--speed", "8"]) == 0
    captured = capsys.readouterr()
    assert "wrote" in captured.out and "frames" in captured.err      # the progress bar
    duration = read_trace(run_dir / "trace.jsonl").times[-1]
    frames = iio.imread(out, index=None)
    assert frames.shape[0] == math.ceil(duration * 5 / 8) + 1
    assert frames.shape[2] == 480 and frames.shape[1] % 16 == 0
    assert not np.array_equal(frames[0], frames[-1])
    assert iio.immeta(out, index=0)["duration"] == 200       # ms a frame: 1 / fps
    assert out.stat().st_size < 2_000_000


def test_animate_default_out_is_in_the_run_folder(run_dir: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    assert main(["animate", str(copy), "--speed", "60", "--quiet"]) == 0
    assert (copy / "run.gif").is_file()


def test_mp4_without_imageio_ffmpeg_is_one_line(run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(animate_mod, "video_support", lambda: False)
    assert main(["animate", str(run_dir), "--out", str(tmp_path / "run.mp4")]) == 2
    assert "imageio-ffmpeg" in _one_line_error(capsys)
    assert not (tmp_path / "run.mp4").exists()


def test_mp4_with_imageio_ffmpeg(run_dir: Path, tmp_path: Path) -> None:
    ffmpeg = pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "run.mp4"
    assert main(["animate", str(run_dir), "--out", str(out), "--speed", "40", "--quiet"]) == 0
    duration = read_trace(run_dir / "trace.jsonl").times[-1]
    assert ffmpeg.count_frames_and_secs(str(out))[0] == math.ceil(duration * 10 / 40) + 1


@pytest.mark.parametrize("cmd", ["animate", "export"])
@pytest.mark.parametrize("case", ["missing", "empty", "garbage", "no-frames", "no-header"])
def test_bad_run_folder_is_one_line_and_exit_2(cmd: str, case: str, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "run"
    if case != "missing":
        d.mkdir()
    if case == "garbage":
        (d / "trace.jsonl").write_bytes(b"\x00\x01 not json\n")
    elif case == "no-frames":
        (d / "trace.jsonl").write_text('{"type": "header", "robots": 1, "formations": []}\n')
    elif case == "no-header":
        (d / "trace.jsonl").write_text('{"type": "frame", "t": 0.0, "poses": [[0, 0, 0]]}\n')
    assert main([cmd, str(d)]) == 2
    assert _one_line_error(capsys).startswith(f"formation {cmd}: ")


@pytest.mark.parametrize("argv", [["--fps", "0"], ["--speed", "-1"], ["--out", "run.png"], ["--fps", "ten"],
                                  ["--frobnicate"]])
def test_bad_animate_flags_are_one_line_and_exit_2(run_dir: Path, argv: list[str],
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["animate", str(run_dir), *argv]) == 2
    _one_line_error(capsys)


def test_bad_record_flag_is_exit_2(scenario: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(scenario), "--out", str(tmp_path / "r"), "--record", "rosbag"]) == 2
    _one_line_error(capsys)
    assert not (tmp_path / "r").exists()


# ---------------------------------------------------------------------------- export
def _read_mcap(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        msgs = [(schema, ch, json.loads(msg.data), msg.log_time) for schema, ch, msg in reader.iter_messages()]
    return summary, meta, msgs


def test_run_record_mcap_holds_every_frame_and_event(run_dir: Path) -> None:
    tr = read_trace(run_dir / "trace.jsonl")
    summary, meta, msgs = _read_mcap(run_dir / "run.mcap")
    by_topic: dict[str, list] = {}
    for _, ch, data, t in msgs:
        by_topic.setdefault(ch.topic, []).append((data, t))
    frames, events = len(tr.times), len(tr.events)
    counts = {topic: len(v) for topic, v in by_topic.items()}
    assert counts["/tf"] == counts["/robots"] == counts["/links"] == frames
    assert counts["/events"] == events
    assert counts["/log"] == sum(e["kind"] != "estimate" for e in tr.events)
    assert counts["/targets"] >= 2                           # at least one per formation
    stats = summary.statistics
    assert stats.message_count == len(msgs)
    assert {summary.channels[c].topic: n for c, n in stats.channel_message_counts.items()} == counts
    # values: poses, times, events as they stand in the trace
    tf0, t0 = by_topic["/tf"][0]
    assert t0 == 0
    for i, (x, y, th) in enumerate(tr.poses[0].tolist()):
        tf = tf0["transforms"][i]
        assert tf["child_frame_id"] == f"robot{i}" and tf["parent_frame_id"] == "world"
        assert (tf["translation"]["x"], tf["translation"]["y"]) == (x, y)
        assert math.isclose(2 * math.atan2(tf["rotation"]["z"], tf["rotation"]["w"]), th, abs_tol=1e-5)
    last, t_last = by_topic["/robots"][-1]
    assert t_last == round(tr.times[-1] * 1e9)
    assert [e["cylinders"][0]["pose"]["position"]["x"] for e in last["entities"]] == tr.poses[-1, :, 0].tolist()
    assert [d for d, _ in by_topic["/events"]] == [{k: v for k, v in e.items() if k != "type"} for e in tr.events]
    assert [t for _, t in by_topic["/events"]] == [round(e["t"] * 1e9) for e in tr.events]
    targets, _ = by_topic["/targets"][-1]
    assert len(targets["entities"][0]["cubes"]) == 2                       # the pair
    assert json.loads(meta["formation"]["header"]) == tr.header
    assert json.loads(meta["formation"]["summary"])["completed"] is True


def test_mcap_schemas_are_foxglove_json_schemas_and_every_channel_validates(run_dir: Path) -> None:
    summary, _, msgs = _read_mcap(run_dir / "run.mcap")
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        assert ch.message_encoding == "json" and schema.encoding == "jsonschema"
        assert schema.name == FOXGLOVE[ch.topic]
        doc = json.loads(schema.data)
        assert isinstance(doc, dict) and doc["type"] == "object" and doc["title"] == schema.name
        Draft202012Validator.check_schema(doc)
    first: dict[str, dict] = {}
    last: dict[str, dict] = {}
    for schema, ch, data, _ in msgs:
        first.setdefault(ch.topic, (schema, data))
        last[ch.topic] = (schema, data)
    for topic in first:
        for schema, data in (first[topic], last[topic]):
            Draft202012Validator(json.loads(schema.data)).validate(data)
    entity = json.loads(summary.schemas[next(c.schema_id for c in summary.channels.values()
                                             if c.topic == "/robots")].data)["properties"]["entities"]["items"]
    assert entity["title"] == "foxglove.SceneEntity"
    assert set(entity["required"]) == {"timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata",
                                       "arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                                       "models"}


def test_export_cli_writes_where_asked(run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x" / "rec.mcap"
    assert main(["export", str(run_dir), "--mcap", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"
    assert out.read_bytes() == (run_dir / "run.mcap").read_bytes()      # the same trace, the same bytes
