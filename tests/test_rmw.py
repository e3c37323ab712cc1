"""transport/rmw.py, rmw_zenoh's wire conventions: checked against rosbags (an independent
CDR and REP-2016 implementation), scipy's rotations, and the examples of rmw_zenoh's
docs/design.md."""

from __future__ import annotations

import math
import random
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from formation.transport import rmw

ODOM, POSE, TWIST, TWIST_S = rmw.TYPES
STORES = {"humble": get_typestore(Stores.ROS2_HUMBLE), "jazzy": get_typestore(Stores.ROS2_JAZZY)}
JAZZY = STORES["jazzy"]
ZID = "aac3178e146ba6f1fc6e6a4085e77f21"      # docs/design.md's listener
STAMP = 1_700_000_000_123_456_789


def _msg(store, name: str, **fields):
    return store.types[name](**fields)


def _header(store, stamp_ns: int, frame_id: str):
    t = _msg(store, "builtin_interfaces/msg/Time", sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    return _msg(store, "std_msgs/msg/Header", stamp=t, frame_id=frame_id)


def _pose(store, x, y, q):
    return _msg(store, "geometry_msgs/msg/Pose", position=_msg(store, "geometry_msgs/msg/Point", x=x, y=y, z=0.0),
                orientation=_msg(store, "geometry_msgs/msg/Quaternion", x=q[0], y=q[1], z=q[2], w=q[3]))


def _twist(store, v, omega):
    vec = store.types["geometry_msgs/msg/Vector3"]
    return _msg(store, "geometry_msgs/msg/Twist", linear=vec(x=v, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=omega))


def _stamp(header) -> int:
    return header.stamp.sec * 10**9 + header.stamp.nanosec


# -- type names and hashes ------------------------------------------------------------------------

@pytest.mark.parametrize("type_name", rmw.TYPES)
def test_type_hashes_are_rosbags_rihs01(type_name: str) -> None:
    for store, distro in ((Stores.ROS2_JAZZY, "jazzy"), (Stores.ROS2_KILTED, "kilted")):
        assert rmw.type_hash(type_name, distro) == get_typestore(store).hash_rihs01(type_name)
    assert rmw.type_hash(type_name, "humble") == "TypeHashNotSupported"


def test_unknown_types_and_distros_are_refused() -> None:
    for call in (lambda: rmw.type_hash("std_msgs/msg/String"), lambda: rmw.type_hash(TWIST, "iron"),
                 lambda: rmw.dds_type("geometry_msgs/msg/Pose")):
        with pytest.raises(ValueError):
            call()
    assert rmw.dds_type(TWIST) == "geometry_msgs::msg::dds_::Twist_"
    assert rmw.dds_type(ODOM) == "nav_msgs::msg::dds_::Odometry_"


# -- names and keys -------------------------------------------------------------------------------

@pytest.mark.parametrize("ns, topic, fq", [
    ("/robot3", "cmd_vel", "/robot3/cmd_vel"), ("robot3", "cmd_vel", "/robot3/cmd_vel"),
    ("/team/robot3", "odom", "/team/robot3/odom"), ("/robot3", "/cmd_vel", "/cmd_vel"),
    ("", "cmd_vel", "/cmd_vel"), ("/", "cmd_vel", "/cmd_vel"), ("/r", "a/b_2", "/r/a/b_2")])
def test_fq_topic(ns: str, topic: str, fq: str) -> None:
    assert rmw.fq_topic(ns, topic) == fq


@pytest.mark.parametrize("ns, topic", [
    ("/robot3", ""), ("/robot3", "/"), ("/robot3", "cmd_vel/"), ("/robot3", "a//b"), ("/robot3", "2go"),
    ("/robot3", "~/cmd_vel"), ("/robot3", "{node}/x"), ("/robot3", "cmd-vel"), ("/robot3", "cmd vel"),
    ("/robot3/", "cmd_vel"), ("//robot3", "cmd_vel"), ("/3robot", "cmd_vel"), ("/robot*", "cmd_vel"),
    ("/", "/x/*"), ("/", "/x/**")])
def test_fq_topic_refuses_invalid_names(ns: str, topic: str) -> None:
    with pytest.raises(ValueError):
        rmw.fq_topic(ns, topic)


def test_data_keys() -> None:
    h = JAZZY.hash_rihs01(TWIST_S)
    assert (rmw.data_key(0, rmw.fq_topic("/robot3", "cmd_vel"), TWIST_S)
            == f"0/robot3/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/{h}")
    humble = rmw.data_key(7, "/cmd_vel", TWIST, "humble")
    assert humble == "7/cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported"
    assert rmw.data_key(0, "/a/b/odom", ODOM).startswith("0/a/b/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_")
    for bad in ((0, "cmd_vel", TWIST), (0, "/cmd_vel/", TWIST), (-1, "/x", TWIST), ("0", "/x", TWIST),
                (0, "/x", "geometry_msgs/msg/Pose")):
        with pytest.raises(ValueError):
            rmw.data_key(*bad)


# -- liveliness tokens ----------------------------------------------------------------------------

def test_tokens_have_design_md_shape() -> None:
    """docs/design.md's listener, node and subscription, with our type in place of String."""
    assert rmw.node_token(2, ZID, 0, "/", "listener") == f"@ros2_lv/2/{ZID}/0/0/NN/%/%/listener"
    sub = rmw.entity_token(2, ZID, 0, 10, "MS", "", "listener", "/chatter", TWIST)
    design = (f"@ros2_lv/2/{ZID}/0/10/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/"
              "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,10:,:,:,,")
    swap = design.replace("std_msgs::msg::dds_::String_", rmw.dds_type(TWIST))
    assert sub == swap.replace(design.split("/")[-2], rmw.type_hash(TWIST))


def test_tokens_mangle_slashes() -> None:
    node = rmw.node_token(0, "1f", 3, "/team/robot3", "formation_agent", enclave="/secure/a")
    assert node == "@ros2_lv/0/1f/3/3/NN/%secure%a/%team%robot3/formation_agent"
    pub = rmw.entity_token(0, "1f", 3, 12, "MP", "/team/robot3", "formation_agent",
                           rmw.fq_topic("/team/robot3", "cmd_vel"), TWIST_S, "humble")
    parts = pub.split("/")
    assert parts[:9] == ["@ros2_lv", "0", "1f", "3", "12", "MP", "%", "%team%robot3", "formation_agent"]
    assert parts[9:] == ["%team%robot3%cmd_vel", "geometry_msgs::msg::dds_::TwistStamped_", "TypeHashNotSupported",
                         rmw.DEFAULT_QOS]
    assert not any(c in pub for c in "*$#?") and "//" not in pub


def test_qos_strings() -> None:
    assert rmw.DEFAULT_QOS == "::,10:,:,:,,"
    assert rmw.qos_key(depth=7) == "::,7:,:,:,,"                  # design.md's talker
    assert rmw.qos_key(depth=42) == "::,:,:,:,,"                  # rmw_zenoh's own default depth
    assert rmw.qos_key(best_effort=True, transient_local=True, depth=1) == "2:1:,1:,:,:,,"


@pytest.mark.parametrize("bad", [
    dict(kind="SS"), dict(zid=""), dict(zid="AAC3"), dict(zid="a/b"), dict(nid=-1), dict(eid=1.5),
    dict(node="my-node"), dict(node="3po"), dict(namespace="/a//b"), dict(fq="chatter"), dict(qos="1/2"),
    dict(qos="::,10"), dict(type_name="std_msgs/msg/String")])
def test_tokens_refuse_invalid_parts(bad: dict) -> None:
    args = dict(domain=0, zid=ZID, nid=0, eid=1, kind="MP", namespace="/", node="n", fq="/chatter", type_name=TWIST)
    with pytest.raises(ValueError):
        rmw.entity_token(**(args | bad))


# -- the attachment -------------------------------------------------------------------------------

def test_attachment_round_trip() -> None:
    gid = rmw.new_gid(random.Random(3))
    assert len(gid) == 16 and gid == rmw.new_gid(random.Random(3)) and len(rmw.new_gid()) == 16
    a = rmw.Attachment(seq=1, stamp_ns=STAMP, gid=gid)
    raw = a.encode()
    assert raw == struct.pack("<qqB", 1, STAMP, 16) + gid and len(raw) == 33
    assert rmw.Attachment.decode(raw) == a
    assert rmw.Attachment.decode(memoryview(raw)) == a
    extreme = rmw.Attachment(seq=2**63 - 1, stamp_ns=-(2**63), gid=bytes(16))
    assert rmw.Attachment.decode(extreme.encode()) == extreme


def test_attachment_rejects_malformed() -> None:
    raw = rmw.Attachment(5, STAMP, bytes(range(16))).encode()
    for bad in (b"", raw[:-1], raw + b"\0", raw[:16] + b"\x0f" + raw[17:], raw[:16] + b"\x10" + raw[17:32],
                raw[:16] + b"\x90\x00" + raw[17:]):
        with pytest.raises(ValueError):
            rmw.Attachment.decode(bad)
    for gid in (bytes(15), bytes(17), "x" * 16):
        with pytest.raises(ValueError):
            rmw.Attachment(1, 0, gid)
    with pytest.raises(ValueError):
        rmw.Attachment(2**63, 0, bytes(16))


# -- CDR: ours decoded by rosbags -----------------------------------------------------------------

@pytest.mark.parametrize("distro", sorted(STORES))
def test_rosbags_reads_our_payloads(distro: str) -> None:
    store = STORES[distro]
    raw = rmw.encode_odometry(STAMP, "odom", "base_link", 1.5, -2.25, 2.5, 0.3, -0.7)
    assert len(raw) == 724
    m = store.deserialize_cdr(raw, ODOM)
    assert m.__msgtype__ == ODOM and _stamp(m.header) == STAMP
    assert (m.header.frame_id, m.child_frame_id) == ("odom", "base_link")
    p, q = m.pose.pose.position, m.pose.pose.orientation
    assert (p.x, p.y, p.z) == (1.5, -2.25, 0.0)
    assert np.allclose([q.x, q.y, q.z, q.w], [0, 0, math.sin(1.25), math.cos(1.25)])
    assert (m.twist.twist.linear.x, m.twist.twist.angular.z) == (0.3, -0.7)
    for cov in (m.pose.covariance, m.twist.covariance):
        assert np.array_equal(cov.reshape(6, 6), np.diag([0.001] * 5 + [0.01]))

    m = store.deserialize_cdr(rmw.encode_pose_stamped(STAMP, "map", -4.0, 8.5, -3.0), POSE)
    assert m.__msgtype__ == POSE and _stamp(m.header) == STAMP and m.header.frame_id == "map"
    q = m.pose.orientation
    assert (m.pose.position.x, m.pose.position.y) == (-4.0, 8.5)
    assert math.isclose(Rotation.from_quat([q.x, q.y, q.z, q.w]).as_euler("ZYX")[0], -3.0)

    raw = rmw.encode_twist(TWIST, STAMP, "ignored", 0.25, -1.5)
    assert len(raw) == 52
    m = store.deserialize_cdr(raw, TWIST)
    assert m.__msgtype__ == TWIST and (m.linear.x, m.linear.y, m.angular.z) == (0.25, 0.0, -1.5)
    m = store.deserialize_cdr(rmw.encode_twist(TWIST_S, STAMP, "robot3/base_link", 0.25, -1.5), TWIST_S)
    assert m.__msgtype__ == TWIST_S and _stamp(m.header) == STAMP and m.header.frame_id == "robot3/base_link"
    assert (m.twist.linear.x, m.twist.angular.z) == (0.25, -1.5)


def test_our_payloads_are_rosbags_bytes() -> None:
    """Byte for byte what rosbags writes for the same message (padding included)."""
    t = _twist(JAZZY, 0.5, 0.1)
    assert rmw.encode_twist(TWIST, 0, "", 0.5, 0.1) == bytes(JAZZY.serialize_cdr(t, TWIST))
    ts = _msg(JAZZY, TWIST_S, header=_header(JAZZY, STAMP, "odom"), twist=t)
    assert rmw.encode_twist(TWIST_S, STAMP, "odom", 0.5, 0.1) == bytes(JAZZY.serialize_cdr(ts, TWIST_S))
    ps = _msg(JAZZY, POSE, header=_header(JAZZY, 5, "odom7"), pose=_pose(JAZZY, 1.0, 2.0, (0, 0, 0, 1)))
    assert rmw.encode_pose_stamped(5, "odom7", 1.0, 2.0, 0.0) == bytes(JAZZY.serialize_cdr(ps, POSE))


# -- CDR: rosbags' decoded by us ------------------------------------------------------------------

@pytest.mark.parametrize("frames", [("odom", "base_link"), ("map", "robot3/base_footprint"), ("", ""),
                                    ("w" * 255, "c")])
def test_we_read_rosbags_payloads(frames: tuple[str, str]) -> None:
    rng = np.random.default_rng(7)
    cov = rng.normal(size=36)
    for _ in range(20):
        q = rng.normal(size=4) * rng.choice([1e-3, 1.0, 1e3])        # any quaternion, not unit
        yaw = Rotation.from_quat(q).as_euler("ZYX")[0]
        x, y, v, w = rng.normal(size=4) * 10
        stamp = int(rng.integers(0, 2**31 * 10**9))
        pwc = _msg(JAZZY, "geometry_msgs/msg/PoseWithCovariance", pose=_pose(JAZZY, x, y, q), covariance=cov)
        twc = _msg(JAZZY, "geometry_msgs/msg/TwistWithCovariance", twist=_twist(JAZZY, v, w), covariance=cov)
        odom = _msg(JAZZY, ODOM, header=_header(JAZZY, stamp, frames[0]), child_frame_id=frames[1], pose=pwc, twist=twc)
        s, dx, dy, dyaw = rmw.decode_pose(ODOM, bytes(JAZZY.serialize_cdr(odom, ODOM)))
        assert (s, dx, dy) == (stamp, x, y) and math.isclose(math.remainder(dyaw - yaw, math.tau), 0, abs_tol=1e-9)
        ps = _msg(JAZZY, POSE, header=_header(JAZZY, stamp, frames[0]), pose=_pose(JAZZY, x, y, q))
        assert rmw.decode_pose(POSE, bytes(JAZZY.serialize_cdr(ps, POSE)))[:3] == (stamp, x, y)
        assert rmw.decode_twist(TWIST, bytes(JAZZY.serialize_cdr(_twist(JAZZY, v, w), TWIST))) == (v, w)
        ts = _msg(JAZZY, TWIST_S, header=_header(JAZZY, stamp, frames[1]), twist=_twist(JAZZY, v, w))
        assert rmw.decode_twist(TWIST_S, bytes(JAZZY.serialize_cdr(ts, TWIST_S))) == (v, w)


def test_round_trip_and_trailing_bytes() -> None:
    raw = rmw.encode_odometry(STAMP, "odom", "base_link", 3.0, 4.0, -2.0, 1.0, 0.5)
    for tail in (b"", b"\0" * 3, b"junk"):
        s, x, y, yaw = rmw.decode_pose(ODOM, raw + tail)
        assert (s, x, y) == (STAMP, 3.0, 4.0) and math.isclose(yaw, -2.0)
    assert rmw.decode_twist(TWIST_S, rmw.encode_twist(TWIST_S, 0, "f", -0.5, 2.0) + b"\0\0") == (-0.5, 2.0)


def test_decoders_reject_malformed() -> None:
    odom = rmw.encode_odometry(STAMP, "odom", "base_link", 3.0, 4.0, 1.0, 1.0, 0.5)
    twist = rmw.encode_twist(TWIST, 0, "", 1.0, 0.5)
    pose = rmw.encode_pose_stamped(STAMP, "odom", 1.0, 2.0, 0.5)
    cases = [(ODOM, odom[:n]) for n in range(len(odom))] + [(TWIST, twist[:n]) for n in range(len(twist))]
    cases += [(POSE, pose[:n]) for n in range(len(pose))]
    cases += [(TWIST, b"\x00\x00\x00\x00" + twist[4:]),                      # big endian
              (TWIST, b"\x00\x03\x00\x00" + twist[4:]),                      # PL_CDR
              (ODOM, odom[:12] + struct.pack("<I", 100_000) + odom[16:]),   # absurd string length
              (ODOM, odom[:12] + struct.pack("<I", 257) + bytes(300)),
              (ODOM, odom[:20] + b"x" + odom[21:]),                          # no NUL at the end
              (ODOM, odom[:12] + b"\x05\0\0\0\xff\xfe\xfd\xfc\0" + odom[17:]),    # not UTF-8
              (ODOM, odom[:8] + struct.pack("<I", 10**9) + odom[12:]),     # nanosec out of range
              (TWIST, twist[:4] + struct.pack("<d", math.nan) + twist[12:]),
              (TWIST, twist[:44] + struct.pack("<d", math.inf)),
              (TWIST, twist[:4] + struct.pack("<d", 1e16) + twist[12:]),
              (POSE, pose[:-32] + bytes(32))]                                # zero quaternion
    for type_name, raw in cases:
        with pytest.raises(ValueError):
            (rmw.decode_twist if "Twist" in type_name else rmw.decode_pose)(type_name, raw)
    with pytest.raises(ValueError):
        rmw.decode_twist(ODOM, odom)
    with pytest.raises(ValueError):
        rmw.decode_pose(TWIST, twist)


@pytest.mark.parametrize("call", [
    lambda: rmw.encode_twist(TWIST, 0, "", math.nan, 0.0), lambda: rmw.encode_twist(ODOM, 0, "", 1.0, 0.0),
    lambda: rmw.encode_twist(TWIST_S, -1, "", 1.0, 0.0), lambda: rmw.encode_twist(TWIST_S, 2**31 * 10**9, "", 1, 0),
    lambda: rmw.encode_twist(TWIST_S, 1.5, "", 1.0, 0.0), lambda: rmw.encode_twist(TWIST_S, 0, "a\0b", 1.0, 0.0),
    lambda: rmw.encode_pose_stamped(0, "x" * 256, 0.0, 0.0, 0.0), lambda: rmw.encode_pose_stamped(0, b"odom", 0, 0, 0),
    lambda: rmw.encode_odometry(0, "odom", "base", 0.0, math.inf, 0.0, 0.0, 0.0)])
def test_encoders_refuse_what_decoders_would(call) -> None:
    with pytest.raises(ValueError):
        call()


# -- garbage in: ValueError or finite values out --------------------------------------------------

def _survives(type_name: str, raw: bytes) -> None:
    try:
        out = (rmw.decode_twist if "Twist" in type_name else rmw.decode_pose)(type_name, raw)
    except ValueError:
        return
    assert all(math.isfinite(v) for v in out)


_VALID = {ODOM: rmw.encode_odometry(STAMP, "odom", "base_link", 1.0, 2.0, 3.0, 0.1, 0.2),
          POSE: rmw.encode_pose_stamped(STAMP, "map", 1.0, 2.0, 3.0),
          TWIST: rmw.encode_twist(TWIST, 0, "", 0.1, 0.2),
          TWIST_S: rmw.encode_twist(TWIST_S, STAMP, "base_link", 0.1, 0.2)}


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(rmw.TYPES), st.binary(max_size=800))
def test_random_bytes(type_name: str, raw: bytes) -> None:
    _survives(type_name, raw)
    _survives(type_name, b"\x00\x01\x00\x00" + raw)
    try:
        a = rmw.Attachment.decode(raw)
    except ValueError:
        return
    assert len(a.gid) == 16


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(rmw.TYPES), st.lists(st.tuples(st.integers(0, 800), st.integers(0, 255)), max_size=8),
       st.integers(0, 800), st.binary(max_size=16))
def test_mutated_payloads(type_name: str, edits: list, cut: int, tail: bytes) -> None:
    raw = bytearray(_VALID[type_name])
    for pos, byte in edits:
        raw[pos % len(raw)] = byte
    _survives(type_name, bytes(raw[:cut]) + tail)
    _survives(type_name, bytes(raw))
    att = bytearray(rmw.Attachment(1, STAMP, bytes(16)).encode())
    for pos, byte in edits:
        att[pos % len(att)] = byte
    try:
        rmw.Attachment.decode(bytes(att[:cut]) + tail)
    except ValueError:
        pass
