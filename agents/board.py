"""The team board: what a robot knows of every robot it has heard of, passed hop by hop.

Each robot writes only its own line (``transport.messages.Entry``) and bumps its version
when the line changes; lines travel in broadcasts and a higher version replaces a lower
one, so the board converges to the truth over any connected graph despite loss, delay
and reordering.

It answers the questions that need the whole team and no central node:

* has every robot settled consensus round r?  (when to move to the next round — and,
  from the ``more`` flags of that very round, whether to do another power iteration:
  every robot reads the same flags, so every robot decides the same);
* has every robot finished formation k?  (the confirmation a switch needs besides eq. 11);
* which roles are taken?  (I^t of Algorithm 1, and the available set I^a).

Who the team is — the pulse (agents/pulse.py).  In each period of ``PULSE`` seconds
every robot sets its own bit in that period's set; sets merge by OR and travel hop by
hop, with digests so that a set the neighbourhood agrees on is not sent again.  A robot
is *live* while its bit is in one of the last K periods' sets (K = stale_after / PULSE
- 1): a crashed robot, or one cut off by a partition, stops counting after about
``stale_after``, whoever is heard directly.  A set is N/8 bytes, so the pulse costs a
few bytes per robot per period, not a line per robot per second.  A robot taken for
gone (dead, by its silence or its liveliness) whose bit is in a period after it went
is live after all — a cut that healed, a stall — though I may never hear it myself
(``merge_pulse`` names it; the actor takes it back, agents/actor.py).  A robot found
dead by a radio neighbour is told of in the pulse (agents/deaths.py, ``told_dead``):
the whole team forgets it, not only the robots that could hear it.

Why "every robot counted" means every robot: every robot of a connected team sets its
bit each period, and a bit crosses one hop per broadcast until every digest agrees; so
within the team's diameter in broadcasts every live robot is a member on every board.
A member whose line has not arrived yet answers "no" to every question (``_unlined``),
and a member's line is the newest I know: every change of a line is news, passed on
in the next broadcast (one hop per broadcast, in order, none skipped), and what a lost
message fails to bring the rotation (agents/gossip.py) brings.  So "every robot
settled", "every robot done" are asked of every live robot and answered from its own
latest word.

What goes in a broadcast, within the room a datagram leaves, is agents/gossip.py's:
my line, the news, the lines first heard lately and a rotating slice of the rest.  When
robots I had stopped counting come back (a partition heals), every line I count is news
once: the other side missed all of it.  No line is re-sent because time passed.

The questions are asked every tick, so the board keeps a census of the lines it counts
(by epoch, round, flags, claims) and answers from it without a pass over the lines.
"""

from __future__ import annotations

import math

from formation.agents.deaths import Deaths
from formation.agents.gossip import Gossip
from formation.agents.pulse import PULSE, Liveness, bits
from formation.transport.messages import Entry, Pulse

_Round = tuple[int, int, bool, bool]        # (epoch, round, stable, more)


def _bump(census: dict, k: object, by: int) -> None:
    c = census.get(k, 0) + by
    if c:
        census[k] = c
    else:
        del census[k]


class Board:
    __slots__ = ("me", "entries", "_version", "changed", "gone", "clock", "_stale_after", "ever",
                 "_stale", "_rounds", "_done", "_epochs", "_claims", "_others",
                 "_gossip",
                 "_pulse", "_exclude", "_unlined", "_healed_at", "keys_version", "_gone_at", "_lapsed",
                 "deaths", "_last")

    def __init__(self, me: int, incarnation: int = 0, stale_after: float | None = None) -> None:
        self.me = me
        # a restarted robot starts a new incarnation: its versions beat every old line
        self._version = incarnation << 24
        self.gone: set[int] = set()
        self._gone_at: dict[int, int] = {}        # gone robot -> the pulse period it went in
        self.deaths = Deaths()                    # robots found dead by a radio neighbour (mine or another's)
        self._last: dict[int, Entry] = {}         # gone robot -> its last line
        self.clock = 0.0
        self._pulse = Liveness(me, self.clock)
        self._exclude = 1 << me                   # me and the robots gone: the pulse marks them not
        self.keys_version = 0                     # changes when which lines are on the board, or counted, does
        self.stale_after = stale_after            # s without a pulse: no longer counted
        self.entries: dict[int, Entry] = {}
        self.ever: set[int] = {me}                # every robot heard of and not known dead
        self.changed = True
        # which lines count: robots with a line but no pulse in the last K periods
        self._stale: set[int] = set()
        self._lapsed: dict[int, float] = {}                # robot -> my clock when it last stopped counting
        # census of the counted lines (mine included), for the questions
        self._rounds: dict[_Round, int] = {}               # (epoch, round, stable, more) -> lines
        self._done: dict[tuple[int, bool], int] = {}       # (epoch, done) -> lines
        self._epochs: dict[int, int] = {}                  # epoch -> lines
        self._claims: dict[int, dict[int, int]] = {}       # epoch -> {robot: role >= 0}
        # (epoch, round) of every other robot's line, counted or not (see ``ahead``)
        self._others: dict[tuple[int, int], int] = {}
        # gossip: news since my last broadcast, lines first heard lately, the rotation
        self._gossip = Gossip()
        self._unlined: set[int] = set()                    # live robots whose line I lack
        self._healed_at = -math.inf
        own = Entry(me, self._version, 0, 0, False, False, -1, False)
        self.entries[me] = own
        self._count(own, 1)

    @property
    def stale_after(self) -> float | None:
        return self._stale_after

    @stale_after.setter
    def stale_after(self, s: float | None) -> None:
        self._stale_after = s
        self._pulse.k = max(1, math.ceil(s / PULSE) - 1) if s is not None else None

    # -- the census --
    def _count(self, e: Entry, by: int) -> None:
        _bump(self._rounds, (e.epoch, e.round, e.stable, e.more), by)
        _bump(self._done, (e.epoch, e.done), by)
        _bump(self._epochs, e.epoch, by)
        if e.role >= 0:
            claims = self._claims.setdefault(e.epoch, {})
            if by > 0:
                claims[e.robot] = e.role
            else:
                del claims[e.robot]
                if not claims:
                    del self._claims[e.epoch]

    @staticmethod
    def _same(a: Entry, b: Entry) -> bool:
        """Same content (the version aside)."""
        return a.epoch == b.epoch and a.round == b.round and a.stable == b.stable and a.more == b.more \
            and a.role == b.role and a.done == b.done

    def _replace(self, old: Entry | None, new: Entry, counted: bool) -> None:
        """``new`` takes the place of ``old`` (None: a robot new to the board); ``counted``:
        the old line was counted (the new one is: it just advanced)."""
        r = new.robot
        self.entries[r] = new
        if old is not None and counted and self._same(old, new):
            return
        if old is not None and counted:
            self._count(old, -1)
        self._count(new, 1)
        if r != self.me:
            if old is not None:
                _bump(self._others, (old.epoch, old.round), -1)
            _bump(self._others, (new.epoch, new.round), 1)

    @property
    def own(self) -> Entry:
        return self.entries[self.me]

    def set_own(self, **fields: int | bool) -> None:
        e = self.own
        new = {f: getattr(e, f) for f in Entry.__struct_fields__}
        new.update(fields)
        if all(new[f] == getattr(e, f) for f in fields):
            return
        self._version += 1
        new["version"] = self._version
        self._replace(e, Entry(**new), True)
        self._gossip.news[self.me] = None
        self.changed = True

    # -- the pulse --
    def tick(self, now: float) -> None:
        """My clock moved on: in a new period I mark myself live, and robots not live in
        the last K periods stop counting."""
        self.clock = now
        p = math.floor(now / PULSE)
        if p <= self._pulse.period:
            return
        for r in bits(self._pulse.advance(p)):
            self._lapse(r)

    def _lapse(self, r: int) -> None:
        """Robot ``r`` was not live in the last K periods: its line stops counting."""
        self._unlined.discard(r)
        if r in self.entries and r not in self._stale:
            self._stale.add(r)
            self._lapsed[r] = self.clock
            self.keys_version += 1
            self._count(self.entries[r], -1)
            self.changed = True

    def _came(self, r: int) -> None:
        """Robot ``r`` (not me, not gone) is live again, or for the first time."""
        if r in self._stale:
            self._stale.discard(r)
            self.keys_version += 1
            self._count(self.entries[r], 1)
            self._heal()
        elif r not in self.entries:
            self._unlined.add(r)
        self.ever.add(r)
        self.changed = True

    def _heal(self) -> None:
        """Robots I had stopped counting are back (a partition healed): they missed what
        my side said meanwhile, so every line I count is news once (at most once per
        stale window)."""
        if self.clock - self._healed_at < (self.stale_after or 0.0):
            return
        self._healed_at = self.clock
        self.deaths.retell(self.clock)
        for r in self.entries:
            if r not in self._stale:
                self._gossip.news[r] = None

    def pulse(self) -> Pulse:
        """The pulse my broadcast carries (agents/pulse.py), with the deaths I tell of."""
        return self._pulse.pulse(self.clock, self.deaths.told(self.clock))

    def merge_pulse(self, sender: int, pulse: Pulse) -> list[int]:
        """A neighbour's pulse: its sets merged into mine, the robots live by them counted,
        and the periods of mine it lacks noted for my next broadcast.  Returns the robots
        gone whose bit is in a period after they went: they live (the actor takes them
        back, ``readmit``)."""
        if sender in self.gone:
            return []
        live = self._pulse
        for came in live.merge(pulse, self._exclude):
            for r in bits(came):
                self._came(r)
        if live.mark(1 << sender, live.period):
            self._came(sender)
        live.compare(sender, pulse, self.clock)
        if not self._gone_at:
            return []
        sets = live.sets.items()
        return sorted(r for r, went in self._gone_at.items() if any(q > went and s >> r & 1 for q, s in sets))

    def told_dead(self, pulse: Pulse) -> list[tuple[int, int]]:
        """The deaths a neighbour's pulse tells of that are news to me and that no bit of
        mine refutes (agents/deaths.py): ``(robot, since)``, to be forgotten
        (``forget(robot, since)``)."""
        if not pulse.dead:
            return []
        latest, gone, me = self._pulse.latest, self.gone, self.me
        return [(r, since) for r, since in pulse.dead
                if r != me and r not in gone and ((q := latest(r)) is None or q < since)]

    def found_since(self, robot: int) -> int:
        """The period from which ``robot``, found dead now, has no bit by my sets."""
        q = self._pulse.latest(robot)
        return q + 1 if q is not None else self._pulse.period - (self._pulse.k or 1)

    # -- lines --
    def merge(self, lines: list[Entry]) -> None:
        entries, me, get = self.entries, self.me, self.entries.get
        # (most lines are not news: a comprehension finds the few that are)
        news = [e for e in lines if (c := get(e.robot)) is None or e.version > c.version]
        for e in news:
            r = e.robot
            cur = entries.get(r)
            if cur is not None and e.version <= cur.version:
                continue                   # (a line twice in one broadcast)
            if r == me or r in self.gone:
                continue
            counted = cur is not None and r not in self._stale
            if cur is None:
                self.keys_version += 1
                self.ever.add(r)
                self._gossip.first_heard(r, self.clock)
                self._unlined.discard(r)
            elif not counted:
                self._stale.discard(r)     # heard of again: counted again
                self.keys_version += 1
            self._replace(cur, e, counted)
            # a line that advanced is word from its robot: live in this period
            self._pulse.mark(1 << r, self._pulse.period)
            self._gossip.news[r] = None
            self.changed = True

    def forget(self, robot: int, since: int | None = None) -> None:
        """A robot is known to be gone (its process died): stop counting it.  With
        ``since`` (``found_since``, or as told), it was found dead by a radio neighbour,
        and I tell the team (agents/deaths.py)."""
        if robot != self.me and since is not None:
            self.deaths.learn(robot, since, self.clock)
        if robot != self.me:
            self.gone.add(robot)
            self._gone_at[robot] = self._pulse.period
            self.ever.discard(robot)
            e = self.entries.pop(robot, None)
            if e is not None:
                self._last[robot] = e
                if robot in self._stale:
                    self._stale.discard(robot)
                else:
                    self._count(e, -1)
                _bump(self._others, (e.epoch, e.round), -1)
            self.keys_version += 1
            self._pulse.drop(robot)
            self._exclude |= 1 << robot
            self._unlined.discard(robot)
            self._pulse.lack.pop(robot, None)
            self._gossip.drop(robot)
            self.changed = True

    def readmit(self, robot: int) -> None:
        """A gone robot is back (a new process): take its lines again, any version."""
        self.gone.discard(robot)
        self._gone_at.pop(robot, None)
        self._last.pop(robot, None)
        self.deaths.lives(robot)
        self._exclude &= ~(1 << robot)

    def lines(self) -> list[Entry]:
        """My line and every line still counted (stale ones die out)."""
        return list(self.live())

    def gossip(self, room: int = 1 << 30) -> list[Entry]:
        """What I pass on in one broadcast, within ``room`` bytes (agents/gossip.py)."""
        return self._gossip.pick(self.entries, self._stale, self.me, self.clock, room)

    def requeue(self, lines: list[Entry]) -> None:
        """Lines a broadcast had to leave out after all: news again, first in line."""
        self._gossip.requeue(lines)

    def live(self):
        """Lines still counted: mine, and those of robots live in the pulse (robots stop
        counting a robot they have not heard of for a while: crashed, or cut off by a
        partition — they cannot tell which)."""
        stale = self._stale
        if not stale:
            yield from self.entries.values()
            return
        for r, e in self.entries.items():
            if r not in stale:
                yield e

    def not_live(self, robots) -> set[int]:
        """Those of ``robots`` (a set or a dict's keys) whose line is not counted — stale,
        gone or not on the board — by set operations, without a pass over them."""
        return (robots - self.entries.keys()) | (self._stale & robots)

    def is_live(self, robot: int) -> bool:
        """Is ``robot``'s line on the board and still counted?"""
        return robot in self.entries and robot not in self._stale

    def quorum(self) -> bool:
        """Do I count a strict majority of the robots I have ever known as live?

        A robot that drops out of the pulse may have crashed or may be cut off by a
        partition; nobody can tell.  Deciding only with a majority means at most one side
        of a partition goes on, so the sides cannot complete the same formation twice
        with different roles; a single crash in a team of three or more keeps a majority."""
        live = len(self.entries) - len(self._stale) + len(self._unlined)
        return 2 * live > len(self.ever)

    def lined(self) -> bool:
        """Is every live member's line in?  Until it is, the claims I read miss some."""
        return not self._unlined

    def known(self) -> list[int]:
        return sorted(e.robot for e in self.live())

    # -- questions (over the lines still counted; a live robot without a line says no) --
    def all_settled(self, epoch: int, rnd: int) -> bool:
        if self._unlined:
            return False
        for ep, r, stable, _ in self._rounds:
            if ep <= epoch and (ep < epoch or r < rnd or (r == rnd and not stable)):
                return False
        return True

    def wants_more(self, epoch: int, rnd: int) -> bool:
        """Another power iteration after round ``rnd``?  Yes if a robot has started one;
        else if most robots in the round want one.  Not "any robot": each judges from its
        own consensus estimate, and in a big team (100 robots) a few are always still off
        by milliradians when their estimates look settled — one of them wanting more every
        round ran the iteration to its cap (30 rounds) whatever the axis's conditioning."""
        want = total = 0
        for (ep, r, _, more), c in self._rounds.items():
            if ep == epoch:
                if r > rnd:
                    return True
                if r == rnd:
                    total += c
                    want += c if more else 0
        return 2 * want > total

    def all_done(self, epoch: int) -> bool:
        if self._unlined:
            return False
        return all(ep > epoch or (ep == epoch and done) for ep, done in self._done)

    def claimed(self, epoch: int) -> bool:
        """Does a robot I count claim a point of formation ``epoch``?"""
        return epoch in self._claims

    def claims(self, epoch: int, stale_too: bool = False) -> dict[int, int]:
        """robot -> claimed role, for robots on formation ``epoch`` that claim one (with
        ``stale_too``, the claims of stale lines as well: their robots may still be there)."""
        out = dict(self._claims.get(epoch, {}))
        if stale_too:
            for r in self._stale:
                e = self.entries[r]
                if e.epoch == epoch and e.role >= 0:
                    out[r] = e.role
        return out

    def idle(self, epoch: int) -> int:
        """Robots I count on formation ``epoch`` that hold no role on it (-1: one of them
        has gone on past it — the team has seen it complete)."""
        if any(ep > epoch for ep in self._epochs):
            return -1
        return self._epochs.get(epoch, 0) - len(self._claims.get(epoch, ()))

    def done_when_gone(self, epoch: int) -> dict[int, int]:
        """robot -> role: robots known gone whose last line said done on a point of
        formation ``epoch`` (a robot done on its point stays on it: its body is there)."""
        return {r: e.role for r, e in self._last.items()
                if e.epoch == epoch and e.done and e.role >= 0 and r in self.gone}

    def dead_since(self, robot: int) -> float | None:
        """Since when (my clock) I take ``robot`` for dead — known gone, or not counted —
        as far as the board tells (None: it counts)."""
        if robot in self._gone_at:
            return self._gone_at[robot] * PULSE
        return self._lapsed.get(robot) if robot in self._stale else None

    def lapsed_within(self, within: float) -> set[int]:
        """Robots I stopped counting less than ``within`` s ago and do not know to be dead
        (a robot in radio range that falls silent is known dead: robot.py): cut off by a
        partition or by distance, they may come back — or died where no live robot is in
        radio range of the body."""
        clock, lapsed = self.clock, self._lapsed
        return {r for r in self._stale if clock - lapsed[r] < within}

    def stale_robots(self) -> frozenset[int]:
        """Robots whose line is on the board but no longer counted."""
        return frozenset(self._stale)

    def population(self, epoch: int) -> int:
        """Robots known to be on formation ``epoch`` or later (for counting roles)."""
        return sum(c for ep, c in self._epochs.items() if ep >= epoch)

    def ahead(self, epoch: int, rnd: int) -> bool:
        """Is any other robot's line — counted or not — past round ``rnd`` of ``epoch``?"""
        return any(ep > epoch or (ep == epoch and r > rnd) for ep, r in self._others)

