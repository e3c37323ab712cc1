"""JSON schemas of the Foxglove messages tools/view/export.py writes, written out here.

They follow Foxglove's published definitions (foxglove-sdk, schemas/jsonschema/*.json):
the same titles, field names, types, enums and required fields, so that Foxglove shows a
channel with schema ``foxglove.SceneUpdate`` in its 3D panel, ``foxglove.FrameTransforms``
as the transform tree and ``foxglove.Log`` in its Log panel.  Only the optional
``message_id`` / ``lineage`` fields and the descriptions are left out.
"""

from __future__ import annotations

from typing import Any

Schema = dict[str, Any]


def _obj(title: str | None, props: dict[str, Schema], required: list[str] | None = None) -> Schema:
    out: Schema = {"type": "object", "properties": props, "required": list(props) if required is None else required}
    if title is not None:
        out = {"title": title, **out}
    return out


def _num() -> Schema:
    return {"type": "number"}


def _time() -> Schema:
    return {"type": "object", "title": "time",
            "properties": {"sec": {"type": "integer", "minimum": 0},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}


def _duration() -> Schema:
    return {"type": "object", "title": "duration",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}


def _enum(title: str, names: list[str]) -> Schema:
    return {"title": title, "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


def _vector3() -> Schema:
    return _obj("foxglove.Vector3", {"x": _num(), "y": _num(), "z": _num()})


def _point3() -> Schema:
    return _obj("foxglove.Point3", {"x": _num(), "y": _num(), "z": _num()})


def _quaternion() -> Schema:
    return _obj("foxglove.Quaternion", {"x": _num(), "y": _num(), "z": _num(), "w": _num()})


def _pose() -> Schema:
    return _obj("foxglove.Pose", {"position": _vector3(), "orientation": _quaternion()})


def _color() -> Schema:
    return _obj("foxglove.Color", {"r": _num(), "g": _num(), "b": _num(), "a": _num()})


def _array(items: Schema) -> Schema:
    return {"type": "array", "items": items}


def _indices() -> Schema:
    return _array({"type": "integer", "minimum": 0})


def _scene_entity() -> Schema:
    boolean, string = {"type": "boolean"}, {"type": "string"}
    shaped = {"pose": _pose(), "size": _vector3(), "color": _color()}
    return _obj("foxglove.SceneEntity", {
        "timestamp": _time(), "frame_id": string, "id": string, "lifetime": _duration(), "frame_locked": boolean,
        "metadata": _array(_obj("foxglove.KeyValuePair", {"key": string, "value": string})),
        "arrows": _array(_obj("foxglove.ArrowPrimitive", {
            "pose": _pose(), "shaft_length": _num(), "shaft_diameter": _num(), "head_length": _num(),
            "head_diameter": _num(), "color": _color()})),
        "cubes": _array(_obj("foxglove.CubePrimitive", dict(shaped))),
        "spheres": _array(_obj("foxglove.SpherePrimitive", dict(shaped))),
        "cylinders": _array(_obj("foxglove.CylinderPrimitive", {
            "pose": _pose(), "size": _vector3(), "bottom_scale": _num(), "top_scale": _num(), "color": _color()})),
        "lines": _array(_obj("foxglove.LinePrimitive", {
            "type": _enum("foxglove.LineType", ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]), "pose": _pose(),
            "thickness": _num(), "scale_invariant": boolean, "points": _array(_point3()), "color": _color(),
            "colors": _array(_color()), "indices": _indices()})),
        "triangles": _array(_obj("foxglove.TriangleListPrimitive", {
            "pose": _pose(), "points": _array(_point3()), "color": _color(), "colors": _array(_color()),
            "indices": _indices()})),
        "texts": _array(_obj("foxglove.TextPrimitive", {
            "pose": _pose(), "billboard": boolean, "font_size": _num(), "scale_invariant": boolean,
            "color": _color(), "text": string})),
        "models": _array(_obj("foxglove.ModelPrimitive", {
            "pose": _pose(), "scale": _vector3(), "color": _color(), "override_color": boolean, "url": string,
            "media_type": string, "data": {"type": "string", "contentEncoding": "base64"}})),
    })


def scene_update() -> Schema:
    deletion = _obj("foxglove.SceneEntityDeletion", {
        "timestamp": _time(), "type": _enum("foxglove.SceneEntityDeletionType", ["MATCHING_ID", "ALL"]),
        "id": {"type": "string"}})
    return _obj("foxglove.SceneUpdate", {"deletions": _array(deletion), "entities": _array(_scene_entity())})


def frame_transforms() -> Schema:
    transform = _obj("foxglove.FrameTransform", {
        "timestamp": _time(), "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": _vector3(), "rotation": _quaternion()})
    return _obj("foxglove.FrameTransforms", {"transforms": _array(transform)})


def log() -> Schema:
    return _obj("foxglove.Log", {
        "timestamp": _time(),
        "level": _enum("foxglove.LogLevel", ["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"]),
        "message": {"type": "string"}, "name": {"type": "string"}, "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0}})


def trace_event() -> Schema:
    """Ours, not Foxglove's: one trace.jsonl event as it stands (docs/design.md), for Plot and
    Raw Messages panels (e.g. ``/events{kind=="estimate"}{robot==0}.z``)."""
    return {"title": "formation.Event", "type": "object",
            "properties": {"t": {"type": "number"}, "robot": {"type": ["integer", "null"]}, "kind": {"type": "string"},
                           "epoch": {"type": ["integer", "null"]}},
            "required": ["t", "robot", "kind"], "additionalProperties": True}
