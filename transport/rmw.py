"""ROS 2's wire over Zenoh as ros2/rmw_zenoh writes it, with no ROS 2 installed: key
expressions, the attachment, liveliness tokens, CDR for the four message types we use.
Pure functions: no session, no event loop, no clock (a caller passes every time).

Sources, ros2/rmw_zenoh as of Jazzy / rolling (files of ``rmw_zenoh_cpp/src/detail/``):
- data key ``<domain>/<topic, outer '/' stripped>/<DDS type>/<type hash>``: ``liveliness_utils.cpp``
  (``TopicInfo``), ``docs/design.md``; the DDS type ``pkg::msg::dds_::Type_``: ``type_support_common.hpp``;
- attachment: int64 LE sequence number, int64 LE source time (ns since the epoch), the GID's
  length (one LEB128 byte, 16), the GID: ``attachment_helpers.cpp``, ``docs/design.md``.  A
  subscriber drops a sample without one and counts a gap in a GID's sequence numbers as lost
  messages (``rmw_subscription_data.cpp``).  rmw_zenoh hashes an entity's token into its GID
  (XXH3-128); ``new_gid`` draws one at random, which a subscriber only reports back;
- liveliness tokens ``@ros2_lv/<domain>/<zid>/<nid>/<id>/<kind>/<enclave>/<namespace>/<node>``
  ``[/<topic>/<type>/<hash>/<qos>]``, '/' in a name written '%': ``liveliness_utils.cpp`` (``Entity``,
  ``mangle_name``, ``qos_to_keyexpr``), ``qos.cpp``.  The pre-1.0 rmw_zenoh of 2023-24 wrote another
  layout (no zid/nid, QoS ``1:2:1,10``).  Humble's rmw_zenoh writes ``TypeHashNotSupported`` for a
  hash.  Tokens only show us in ``ros2 node list`` / ``topic list``: data flows on the data key.

CDR (XCDR1, little endian, as Fast-CDR writes it for ROS): the header ``00 01 <options>``, then
fields aligned to their size counted from the byte after it; a string is a uint32 length that
counts its NUL, the bytes, the NUL.  The decoders raise ValueError, and only ValueError, on what
they cannot vouch for: another header, a field past the end, a frame id over ``MAX_STRING``
bytes, a number not finite or over ``LIMIT`` (transport/messages.py's bound), a nanosec outside
[0, 1e9).  Bytes after the message are ignored.  Type hashes (REP-2016) are constants, checked
against rosbags' ``hash_rihs01`` by tests/test_rmw.py.
"""

from __future__ import annotations

import math
import random
import re
import struct
from dataclasses import dataclass

from formation.transport.messages import LIMIT

TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped",
         "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
DISTROS = ("humble", "jazzy", "kilted")
NO_HASH = "TypeHashNotSupported"            # what Humble writes where a type hash goes
_HASHES = {                                 # RIHS01, the same in Jazzy and Kilted
    "nav_msgs/msg/Odometry": "3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "geometry_msgs/msg/PoseStamped": "10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "geometry_msgs/msg/Twist": "9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "geometry_msgs/msg/TwistStamped": "5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
}
MAX_STRING = 255                            # bytes of a frame id, its NUL not counted


def _check_type(type_name: str, allowed: tuple[str, ...] = TYPES) -> None:
    if type_name not in allowed:
        raise ValueError(f"type {type_name!r} is not one of {allowed}")


def type_hash(type_name: str, distro: str = "jazzy") -> str:
    _check_type(type_name)
    if distro not in DISTROS:
        raise ValueError(f"distro {distro!r} is not one of {DISTROS}")
    return NO_HASH if distro == "humble" else "RIHS01_" + _HASHES[type_name]


def dds_type(type_name: str) -> str:
    _check_type(type_name)
    pkg, kind, name = type_name.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


# -- names (rmw/src/validate_full_topic_name.c, validate_node_name.c) ------------------------------

_FQ = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")   # absolute, no '//', no trailing '/', no token 0-9...
_NODE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_ZID = re.compile(r"[0-9a-f]{1,32}")              # a Zenoh id as zenoh writes it: hex, up to 16 bytes
_QOS = re.compile(r"\d*:\d*:\d*,\d*:\d*,\d*:\d*,\d*:\d*,\d*,\d*", re.ASCII)


def _namespace(namespace: str) -> str:
    """'/' for the root namespace, else the absolute namespace (rcl prefixes a relative one)."""
    if namespace in ("", "/"):
        return "/"
    ns = namespace if namespace.startswith("/") else "/" + namespace
    if not _FQ.fullmatch(ns):
        raise ValueError(f"invalid ROS namespace {namespace!r}")
    return ns


def fq_topic(namespace: str, topic: str) -> str:
    """The fully qualified name of ``topic`` for a node in ``namespace``; private (``~``) and
    substituted (``{node}``) names are not supported."""
    ns = _namespace(namespace)
    fq = topic if topic.startswith("/") else ns.rstrip("/") + "/" + topic
    if not _FQ.fullmatch(fq):
        raise ValueError(f"invalid ROS topic name {topic!r} (in namespace {namespace!r})")
    return fq


def _fq(fq: str) -> str:
    if not _FQ.fullmatch(fq):
        raise ValueError(f"{fq!r} is not a fully qualified topic name")
    return fq


def _domain(domain: int) -> int:
    if not isinstance(domain, int) or domain < 0:    # rcl and rmw_zenoh take any size_t
        raise ValueError(f"invalid ROS domain id {domain!r}")
    return domain


def data_key(domain: int, fq: str, type_name: str, distro: str = "jazzy") -> str:
    return f"{_domain(domain)}/{_fq(fq).strip('/')}/{dds_type(type_name)}/{type_hash(type_name, distro)}"


# -- liveliness tokens (liveliness_utils.cpp) ------------------------------------------------------

def qos_key(best_effort: bool = False, transient_local: bool = False, depth: int = 10) -> str:
    """rmw_zenoh's ``qos_to_keyexpr``: reliability:durability:history,depth:deadline:lifespan:
    liveliness,lease, each field empty where it equals rmw_zenoh's default (reliable, volatile,
    keep last 42, the rest infinite/automatic; ``qos.cpp``).  Enum values from rmw/types.h."""
    if not isinstance(depth, int) or depth < 1:
        raise ValueError(f"invalid history depth {depth!r}")
    return f"{'2' if best_effort else ''}:{'1' if transient_local else ''}:,{'' if depth == 42 else depth}:,:,:,,"


DEFAULT_QOS = qos_key()                    # "::,10:,:,:,,": rmw_qos_profile_default (keep last 10)


def _prefix(domain: int, zid: str, nid: int, eid: int, kind: str, namespace: str, node: str,
            enclave: str) -> str:
    if not _ZID.fullmatch(zid):
        raise ValueError(f"invalid Zenoh id {zid!r}")
    if not (isinstance(nid, int) and isinstance(eid, int) and nid >= 0 and eid >= 0):
        raise ValueError(f"invalid node/entity id {nid!r}/{eid!r}")
    if not _NODE.fullmatch(node):
        raise ValueError(f"invalid ROS node name {node!r}")
    mangle = str.maketrans("/", "%")
    return (f"@ros2_lv/{_domain(domain)}/{zid}/{nid}/{eid}/{kind}/{_namespace(enclave).translate(mangle)}"
            f"/{_namespace(namespace).translate(mangle)}/{node}")


def node_token(domain: int, zid: str, nid: int, namespace: str, node: str, enclave: str = "") -> str:
    return _prefix(domain, zid, nid, nid, "NN", namespace, node, enclave)


def entity_token(domain: int, zid: str, nid: int, eid: int, kind: str, namespace: str, node: str, fq: str,
                 type_name: str, distro: str = "jazzy", qos: str = DEFAULT_QOS) -> str:
    if kind not in ("MP", "MS"):
        raise ValueError(f"entity kind {kind!r} is neither 'MP' (publisher) nor 'MS' (subscription)")
    if not _QOS.fullmatch(qos):
        raise ValueError(f"{qos!r} is not an rmw_zenoh QoS string")
    return (f"{_prefix(domain, zid, nid, eid, kind, namespace, node, '')}/{_fq(fq).replace('/', '%')}"
            f"/{dds_type(type_name)}/{type_hash(type_name, distro)}/{qos}")


# -- the attachment (attachment_helpers.cpp) -------------------------------------------------------

_ATT = struct.Struct("<qqB")
GID_SIZE = 16                              # RMW_GID_STORAGE_SIZE


@dataclass(frozen=True)
class Attachment:
    seq: int                               # the publisher's sequence number, 1 for its first sample
    stamp_ns: int                          # source time, ns since the Unix epoch
    gid: bytes                             # the publisher's GID, 16 bytes

    def __post_init__(self) -> None:
        if not (isinstance(self.gid, bytes) and len(self.gid) == GID_SIZE):
            raise ValueError(f"a GID is {GID_SIZE} bytes")
        if not all(isinstance(v, int) and -(2**63) <= v < 2**63 for v in (self.seq, self.stamp_ns)):
            raise ValueError("seq and stamp_ns are int64")

    def encode(self) -> bytes:
        return _ATT.pack(self.seq, self.stamp_ns, GID_SIZE) + self.gid

    @classmethod
    def decode(cls, raw: bytes) -> Attachment:
        raw = bytes(raw)
        if len(raw) != _ATT.size + GID_SIZE or raw[_ATT.size - 1] != GID_SIZE:
            raise ValueError(f"an attachment is {_ATT.size + GID_SIZE} bytes with a {GID_SIZE}-byte GID")
        seq, stamp_ns, _ = _ATT.unpack_from(raw)
        return cls(seq, stamp_ns, raw[_ATT.size:])


def new_gid(rng: random.Random | None = None) -> bytes:
    return (rng or random.SystemRandom()).randbytes(GID_SIZE)


# -- CDR ------------------------------------------------------------------------------------------

_CDR_LE = b"\x00\x01\x00\x00"
_TIME, _U32 = struct.Struct("<iI"), struct.Struct("<I")
_D6, _D7 = struct.Struct("<6d"), struct.Struct("<7d")
# Odometry's covariances: ros2_controllers' diff_drive_controller's suggested start (its
# diff_drive_controller_parameter.yaml), row-major 6x6 over x y z roll pitch yaw.  Not zeros:
# zero variance reads as certainty to a filter such as robot_localization.
_COV_DIAG = (0.001, 0.001, 0.001, 0.001, 0.001, 0.01)
_COV = struct.pack("<36d", *(_COV_DIAG[i // 6] if i % 7 == 0 else 0.0 for i in range(36)))


def _finite(values: tuple[float, ...]) -> tuple[float, ...]:
    if not all(math.isfinite(v) and abs(v) <= LIMIT for v in values):
        raise ValueError(f"a number not finite or over {LIMIT:g}")
    return values


class _Out:
    def __init__(self) -> None:
        self.buf = bytearray(_CDR_LE)

    def pack(self, fmt: struct.Struct, *values: float) -> _Out:
        self.buf += bytes(-(len(self.buf) - 4) % (8 if fmt.format.endswith("d") else 4)) + fmt.pack(*values)
        return self

    def string(self, s: str) -> _Out:
        raw = s.encode() if isinstance(s, str) else None
        if raw is None or len(raw) > MAX_STRING or b"\0" in raw:
            raise ValueError(f"a frame id is a string of at most {MAX_STRING} bytes, no NUL")
        self.pack(_U32, len(raw) + 1).buf += raw + b"\0"
        return self

    def header(self, stamp_ns: int, frame_id: str) -> _Out:
        if not (isinstance(stamp_ns, int) and 0 <= stamp_ns < 2**31 * 10**9):
            raise ValueError(f"stamp {stamp_ns!r} ns does not fit builtin_interfaces/Time")
        sec, nanosec = divmod(stamp_ns, 10**9)
        return self.pack(_TIME, sec, nanosec).string(frame_id)


class _In:
    def __init__(self, payload: bytes) -> None:
        self.raw, self.pos = bytes(payload), 4
        if self.raw[:2] != _CDR_LE[:2] or len(self.raw) < 4:
            raise ValueError("not a little-endian CDR payload (header 00 01 ..)")

    def take(self, n: int, align: int) -> int:
        start = self.pos + (-(self.pos - 4) % align)
        if start + n > len(self.raw):
            raise ValueError("CDR payload truncated")
        self.pos = start + n
        return start

    def unpack(self, fmt: struct.Struct) -> tuple:
        return fmt.unpack_from(self.raw, self.take(fmt.size, 8 if fmt.format.endswith("d") else 4))

    def string(self) -> str:
        (n,) = self.unpack(_U32)
        if n > MAX_STRING + 1:
            raise ValueError(f"a string of {n} bytes, over {MAX_STRING + 1}")
        raw = self.raw[self.take(n, 1):self.pos]
        if n and raw[-1] != 0:
            raise ValueError("a string without its NUL")
        try:
            return raw[:-1].decode()
        except UnicodeDecodeError:
            raise ValueError("a string not UTF-8") from None

    def header(self) -> int:
        sec, nanosec = self.unpack(_TIME)
        if nanosec >= 10**9:
            raise ValueError(f"nanosec {nanosec} outside [0, 1e9)")
        self.string()
        return sec * 10**9 + nanosec


def _quat(theta: float) -> tuple[float, float, float, float]:
    return 0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)


def _yaw(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw of any nonzero quaternion, scaled first so that no square overflows."""
    m = max(abs(qx), abs(qy), abs(qz), abs(qw))
    if m == 0.0:
        raise ValueError("a zero quaternion")
    x, y, z, w = qx / m, qy / m, qz / m, qw / m
    return math.atan2(2 * (w * z + x * y), w * w + x * x - y * y - z * z)


def encode_odometry(stamp_ns: int, frame_id: str, child_frame_id: str, x: float, y: float, theta: float,
                    v: float, omega: float) -> bytes:
    _finite((x, y, theta, v, omega))
    out = _Out().header(stamp_ns, frame_id).string(child_frame_id)
    out.pack(_D7, x, y, 0.0, *_quat(theta)).buf += _COV
    out.pack(_D6, v, 0.0, 0.0, 0.0, 0.0, omega).buf += _COV
    return bytes(out.buf)


def encode_pose_stamped(stamp_ns: int, frame_id: str, x: float, y: float, theta: float) -> bytes:
    _finite((x, y, theta))
    return bytes(_Out().header(stamp_ns, frame_id).pack(_D7, x, y, 0.0, *_quat(theta)).buf)


def encode_twist(type_name: str, stamp_ns: int, frame_id: str, v: float, omega: float) -> bytes:
    _check_type(type_name, TYPES[2:])
    _finite((v, omega))
    out = _Out().header(stamp_ns, frame_id) if type_name.endswith("Stamped") else _Out()
    return bytes(out.pack(_D6, v, 0.0, 0.0, 0.0, 0.0, omega).buf)


def decode_pose(type_name: str, payload: bytes) -> tuple[int, float, float, float]:
    """(stamp_ns, x, y, yaw) of an Odometry or a PoseStamped."""
    _check_type(type_name, TYPES[:2])
    cdr = _In(payload)
    stamp_ns = cdr.header()
    odometry = type_name == TYPES[0]
    if odometry:
        cdr.string()
    x, y, _z, *q = _finite(cdr.unpack(_D7))
    if odometry:                           # the rest must be there: covariance, twist, covariance
        cdr.take(288, 8)
        _finite(cdr.unpack(_D6))
        cdr.take(288, 8)
    return stamp_ns, x, y, _yaw(*q)


def decode_twist(type_name: str, payload: bytes) -> tuple[float, float]:
    """(linear.x, angular.z) of a Twist or a TwistStamped."""
    _check_type(type_name, TYPES[2:])
    cdr = _In(payload)
    if type_name.endswith("Stamped"):
        cdr.header()
    lx, _, _, _, _, az = _finite(cdr.unpack(_D6))
    return lx, az
