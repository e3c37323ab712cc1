"""Teams apart: two teams on one Zenoh network never see each other's messages, a robot
refuses a message of another team, and the deployment examples (mutual TLS, access
control; tools/launch/zenoh-examples/) load, open, and do what they say on loopback.

Every wait is a failure bound only; every session a test opens is closed in a
``finally`` (an AsyncExitStack).  The TLS tests make a throwaway CA with ``openssl``
and are skipped where it is missing.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import shutil
import subprocess
from pathlib import Path

import pytest
import zenoh
from livebus import sync, wait_until

from formation.agents.robot import Robot
from formation.scenarios.load import from_dict
from formation.tools.launch.run import agent_config
from formation.tools.launch.spawn import free_port
from formation.transport import messages as m
from formation.transport.auth import AuthBus
from formation.transport.bus import Bus, Inbox, key
from formation.transport.memory import MemoryBus
from formation.transport.zenoh import ZenohBus, ZenohOptions, open_session

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "tools" / "launch" / "zenoh-examples"
SETTLE = 0.3                       # s: after the last expected message, time for a stray one
TEAMS = ("red", "blue")
KEYS = {"red": b"red team key, at least 16 bytes", "blue": b"blue team key, at least 16 bytes"}
_serial = itertools.count(1)

needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed")




async def _open(stack: contextlib.AsyncExitStack, opts: ZenohOptions) -> ZenohBus:
    loop = asyncio.get_running_loop()
    bus = ZenohBus(await loop.run_in_executor(None, open_session, opts), loop)
    stack.push_async_callback(bus.close)
    return bus


def _state(sender: int, team: str, seq: int) -> bytes:
    return m.encode(m.State(sender, team, 0, seq, 0.0, 0.0, 0.0, 0.0, 0.0, 0, None, [], -1, 1.0, 0.0, []))


def _pose(robot: int, team: str) -> bytes:
    # the team is in the numbers too, so that a payload from the wrong team shows
    return m.encode(m.Pose(robot, 0.0, float(TEAMS.index(team)), 0.0, 0.0))


# --------------------------------------------------------------------------- two teams, one network


@pytest.mark.parametrize("keyed", [False, True], ids=["plain", "team-keys"])
async def test_two_teams_on_one_zenoh_network_never_see_each_other(keyed: bool) -> None:
    """Robot 0 of each team on session A, robot 1 on session B, each team's world on the
    other session than its robot 0; every one publishes, and a sniffer per team listens to
    its whole prefix ``formation/<team>/**``."""
    rounds = 20
    port = free_port()
    async with contextlib.AsyncExitStack() as stack:
        a = await _open(stack, ZenohOptions(listen=[f"tcp/127.0.0.1:{port}"]))
        b = await _open(stack, ZenohOptions(connect=[f"tcp/127.0.0.1:{port}"], listen=["tcp/127.0.0.1:0"]))
        await wait_until(lambda: a.peers() >= 1 and b.peers() >= 1, "the two sessions see each other")

        def bus(session: ZenohBus, team: str) -> Bus:
            return AuthBus(session, KEYS[team]) if keyed else session

        robots = {(t, 0): bus(a, t) for t in TEAMS} | {(t, 1): bus(b, t) for t in TEAMS}
        worlds = {"red": bus(b, "red"), "blue": bus(a, "blue")}
        inbox = {rt: Inbox() for rt in robots}
        sniffer = {t: Inbox() for t in TEAMS}
        for (team, rid), rb in robots.items():
            rb.subscribe(key(team, "r2r") + "/*", inbox[team, rid], owner=rid)
            rb.subscribe(key(team, "pose", rid), inbox[team, rid])
            rb.subscribe(key(team, "control"), inbox[team, rid])
        for team in TEAMS:
            robots[team, 1].subscribe(f"formation/{team}/**", sniffer[team])
        await sync(a, b)
        await sync(b, a)

        for seq in range(1, rounds + 1):
            for (team, rid), rb in robots.items():
                rb.publish(key(team, "r2r", rid), _state(rid, team, seq))
            for team, wb in worlds.items():
                for rid in (0, 1):
                    wb.publish(key(team, "pose", rid), _pose(rid, team))
        for team, wb in worlds.items():
            wb.publish(key(team, "control"), m.encode(m.Control("stop", 0.0)))

        # each robot: the other robot's States, its own poses, one control
        expected = rounds + rounds + 1
        for rt, ib in inbox.items():
            await wait_until(lambda ib=ib: len(ib) >= expected, f"{expected} messages for {rt}")
        # each sniffer: both robots' States, both robots' poses, one control
        for team, ib in sniffer.items():
            await wait_until(lambda ib=ib: len(ib) >= 4 * rounds + 1, f"sniffer of {team}")
        await asyncio.sleep(SETTLE)

        for (team, rid), ib in inbox.items():
            got = ib.drain()
            assert len(got) == expected
            assert all(k.startswith(f"formation/{team}/") for k, _ in got), (team, rid)
            for _, payload in got:
                msg = m.decode(payload)
                if isinstance(msg, m.State):
                    assert msg.team == team and msg.sender == 1 - rid
                elif isinstance(msg, m.Pose):
                    assert msg.robot == rid and msg.x == TEAMS.index(team)
                else:
                    assert isinstance(msg, m.Control)
        for team, ib in sniffer.items():
            got = ib.drain()
            assert len(got) == 4 * rounds + 1 and all(k.startswith(f"formation/{team}/") for k, _ in got)
        assert a.counters.rejected == 0 and b.counters.rejected == 0


# --------------------------------------------------------------------------- the team field


def _team_scenario(team: str) -> dict:
    return {"name": "teams", "team": team, "robots": {"count": 2, "start": [[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]]},
            "formations": [{"name": "pair", "points": [[0.0, 0.0], [0.4, 0.0]]}]}


async def test_a_robot_rejects_a_message_of_another_team_on_its_own_key() -> None:
    bus = MemoryBus()
    robot = Robot(0, agent_config(from_dict(_team_scenario("red"))), bus)
    try:
        k = key("red", "r2r", 1)                    # the right key, the wrong team inside
        bus.publish(k, _state(1, "blue", 1))
        bus.publish(k, m.encode(m.Negotiate(1, "blue", 0, 0, 0, 0.0, True, 1)))
        bus.publish(k, m.encode(m.Verdict(1, "blue", 0, 0, 0, 1, 1)))
        bus.publish(key("blue", "r2r", 1), _state(1, "blue", 2))    # not even delivered: another prefix
        for kk, payload in robot.inbox.drain():
            robot._dispatch(kk, payload)
        assert bus.counters.reasons == {"wrong-team": 3}
        assert robot.peers == {}
        bus.publish(k, _state(1, "red", 3))          # the same message of its own team is taken
        for kk, payload in robot.inbox.drain():
            robot._dispatch(kk, payload)
        assert set(robot.peers) == {1} and bus.counters.reasons == {"wrong-team": 3}
    finally:
        robot.stop()
        await bus.close()


# --------------------------------------------------------------------------- the examples


def test_every_example_config_loads() -> None:
    files = sorted(EXAMPLES.glob("*.json5"))
    assert {f.name for f in files} >= {"tls-peer.json5", "acl-peer.json5"}
    for f in files:
        zenoh.Config.from_file(str(f))              # zenoh 1.x rejects unknown fields and values


async def test_the_acl_example_opens_on_loopback_and_denies_peers_it_cannot_name() -> None:
    """acl-peer.json5 names its subjects by certificate; a plain-TCP peer is nobody, so
    nothing it publishes gets in, while a session without the ACL hears it fine."""
    acl = str(EXAMPLES / "acl-peer.json5")
    p_acl, p_open = free_port(), free_port()
    async with contextlib.AsyncExitStack() as stack:
        guarded = await _open(stack, ZenohOptions(config=acl, listen=[f"tcp/127.0.0.1:{p_acl}"]))
        control = await _open(stack, ZenohOptions(listen=[f"tcp/127.0.0.1:{p_open}"]))
        talker = await _open(stack, ZenohOptions(connect=[f"tcp/127.0.0.1:{p_acl}", f"tcp/127.0.0.1:{p_open}"],
                                                 listen=["tcp/127.0.0.1:0"]))
        await wait_until(lambda: talker.peers() >= 2 and guarded.peers() >= 1, "the talker's links are up")
        rx_guarded, rx_control = Inbox(), Inbox()
        guarded.subscribe("formation/red/**", rx_guarded)
        control.subscribe("formation/red/**", rx_control)
        await sync(talker, control)

        async def talk() -> None:
            while True:
                talker.publish("formation/red/r2r/1", b"hello")
                await asyncio.sleep(0.01)

        t = asyncio.create_task(talk())
        try:
            await wait_until(lambda: len(rx_control) >= 20, "the talker is heard without the ACL")
            await asyncio.sleep(SETTLE)
        finally:
            t.cancel()
            await asyncio.gather(t, return_exceptions=True)
        assert len(rx_guarded) == 0


# --------------------------------------------------------------------------- mutual TLS


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=60)


def _ca(d: Path, name: str) -> tuple[Path, Path]:
    cert, pkey = d / f"{name}.pem", d / f"{name}-key.pem"
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", str(pkey), "-out", str(cert), "-days", "1", "-subj", f"/CN={name}",
             "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign")
    return cert, pkey


def _cert(d: Path, ca: tuple[Path, Path], cn: str) -> tuple[Path, Path]:
    """A node certificate for ``cn``, valid for 127.0.0.1 and localhost, server and client."""
    cert, pkey, csr, ext = d / f"{cn}.pem", d / f"{cn}-key.pem", d / f"{cn}.csr", d / f"{cn}.ext"
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", str(pkey), "-out", str(csr), "-subj", f"/CN={cn}")
    ext.write_text("basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n"
                   "extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=IP:127.0.0.1,DNS:localhost\n")
    _openssl("x509", "-req", "-in", str(csr), "-CA", str(ca[0]), "-CAkey", str(ca[1]), "-set_serial",
             str(next(_serial)), "-days", "1", "-out", str(cert), "-extfile", str(ext))
    return cert, pkey


def _config(d: Path, example: str, ca: Path, node: tuple[Path, Path], name: str) -> str:
    """The example file with this node's files in place of the placeholder paths."""
    text = (EXAMPLES / example).read_text()
    for old, new in (("/etc/formation/tls/ca.pem", ca), ("/etc/formation/tls/node.pem", node[0]),
                     ("/etc/formation/tls/node-key.pem", node[1])):
        assert old in text, (example, old)
        text = text.replace(old, str(new))
    assert "/etc/formation" not in text
    path = d / f"{name}-{example}"
    path.write_text(text)
    return str(path)


@pytest.fixture
def pki(tmp_path: Path) -> dict[str, tuple[Path, Path]]:
    """The team's CA and node certificates, plus a rogue CA's node."""
    ca = _ca(tmp_path, "team-ca")
    rogue = _ca(tmp_path, "rogue-ca")
    out = {"ca": ca, "rogue": _cert(tmp_path, rogue, "red-robot-1")}
    for cn in ("red-world", "red-robot-0", "blue-robot-0"):
        out[cn] = _cert(tmp_path, ca, cn)
    return out


@needs_openssl
async def test_mtls_peers_connect_and_a_put_gets_through(tmp_path: Path, pki: dict) -> None:
    ca = pki["ca"][0]
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    async with contextlib.AsyncExitStack() as stack:
        world = await _open(stack, ZenohOptions(config=_config(tmp_path, "tls-peer.json5", ca, pki["red-world"], "w"),
                                                listen=[ep]))
        robot = await _open(stack, ZenohOptions(
            config=_config(tmp_path, "tls-peer.json5", ca, pki["red-robot-0"], "r0"),
            connect=[ep], listen=["tls/127.0.0.1:0"]))
        await wait_until(lambda: world.peers() >= 1 and robot.peers() >= 1, "the TLS link is up")
        rx = Inbox()
        world.subscribe("formation/red/cmd/*", rx)
        await sync(robot, world)
        robot.publish("formation/red/cmd/0", b"over tls")
        await wait_until(lambda: len(rx) >= 1, "the put over TLS")
        assert rx.drain() == [("formation/red/cmd/0", b"over tls")]

        # zenoh.open() does not fail when the handshake does: a certificate of another CA
        # gives a session that simply has no peers
        rogue = await _open(stack, ZenohOptions(config=_config(tmp_path, "tls-peer.json5", ca, pki["rogue"], "x"),
                                                connect=[ep], listen=["tls/127.0.0.1:0"]))
        await asyncio.sleep(1.0)
        assert rogue.peers() == 0 and world.peers() == 1


@needs_openssl
async def test_acl_over_mtls_lets_only_the_team_and_only_its_keys_in(tmp_path: Path, pki: dict) -> None:
    """The world runs acl-peer.json5; a red robot gets in on formation/red/** only; a blue
    robot with a certificate of the same CA (another team on a shared CA) gets nowhere."""
    ca = pki["ca"][0]
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    async with contextlib.AsyncExitStack() as stack:
        world = await _open(stack, ZenohOptions(config=_config(tmp_path, "acl-peer.json5", ca, pki["red-world"], "w"),
                                                listen=[ep]))
        red = await _open(stack, ZenohOptions(config=_config(tmp_path, "tls-peer.json5", ca, pki["red-robot-0"], "r"),
                                              connect=[ep], listen=["tls/127.0.0.1:0"]))
        blue = await _open(stack, ZenohOptions(config=_config(tmp_path, "tls-peer.json5", ca, pki["blue-robot-0"],
                                                              "b"), connect=[ep], listen=["tls/127.0.0.1:0"]))
        await wait_until(lambda: world.peers() >= 2 and red.peers() >= 1 and blue.peers() >= 1,
                         "both robots' TLS links are up (the ACL filters messages, not links)")
        rx = Inbox()
        world.subscribe("formation/red/r2r/*", rx)
        world.subscribe("formation/blue/r2r/*", rx)
        await sync(red, world, "formation/red/sync")     # the ACL lets nothing else through

        async def talk() -> None:
            for i in itertools.count():
                blue.publish("formation/red/r2r/1", b"blue on red %d" % i)
                blue.publish("formation/blue/r2r/0", b"blue on blue %d" % i)
                red.publish("formation/blue/r2r/0", b"red on blue %d" % i)
                red.publish("formation/red/r2r/0", b"red on red %d" % i)
                await asyncio.sleep(0.01)

        t = asyncio.create_task(talk())
        try:
            await wait_until(lambda: len(rx) >= 20, "the red robot's messages on its own keys")
            await asyncio.sleep(SETTLE)
        finally:
            t.cancel()
            await asyncio.gather(t, return_exceptions=True)
        got = rx.drain()
        assert {k for k, _ in got} == {"formation/red/r2r/0"}
        assert all(p.startswith(b"red on red ") for _, p in got)
