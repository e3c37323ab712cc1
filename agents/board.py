"""The team board: what a robot knows of every robot it has heard of, passed hop by hop.

Each robot writes only its own line (``transport.messages.Entry``) and bumps its version;
lines travel in every broadcast and a higher version replaces a lower one, so the board
converges to the truth over any connected graph despite loss, delay and reordering.

It answers the questions that need the whole team and no central node:

* has every robot settled consensus round r?  (when to move to the next round — and,
  from the ``more`` flags of that very round, whether to do another power iteration:
  every robot reads the same flags, so every robot decides the same);
* has every robot finished formation k?  (the confirmation a switch needs besides eq. 11);
* which roles are taken?  (I^t of Algorithm 1, and the available set I^a).

Why "every robot known" means every robot: a robot declares a round settled only once
it has heard all its radio neighbours in that round, and its line travels with the
board of the robot that relayed it, which already held those neighbours' lines; so by
the time the settled line of every known robot has arrived, every robot of a connected
team is known.

What goes in a broadcast (``gossip``): a board of up to ``GOSSIP_FULL`` counted lines goes
whole, as above.  A larger one would make every message O(N) and the team's traffic
O(N²) per tick, so it carries my line, the lines that advanced since my last broadcast
(news still travels one hop per broadcast), the lines first heard in the last
``GOSSIP_NEW_FOR`` seconds, and a rotating slice of the rest (anti-entropy: a line a
neighbour missed, or a new neighbour, is made up within one rotation).  Every line still
reaches everyone despite loss: the rotation repeats every counted line, and every
robot's heartbeat (once a second) is news that floods the team.  A robot new to me goes
out with everything I pass on while it is new, so in the argument above its line still
travels with the settled lines I relay; what a lost message fails to bring, the next
heartbeat's flood brings within a second — far sooner than a consensus round settles.

The questions are asked every tick, so the board keeps a census of the lines it counts
(by epoch, round, flags, claims) and answers from it without a pass over the lines.
"""

from __future__ import annotations

import msgspec

from formation.transport.messages import Entry

GOSSIP_FULL = 24           # a board of up to this many counted lines goes whole in a broadcast
GOSSIP_SLICE = 4           # larger: this many of the other lines per broadcast, in rotation
GOSSIP_NEW_FOR = 2.0       # s (my clock): a line first heard this recently goes in every broadcast

_Round = tuple[int, int, bool, bool]        # (epoch, round, stable, more)


def _bump(census: dict, k: object, by: int) -> None:
    c = census.get(k, 0) + by
    if c:
        census[k] = c
    else:
        del census[k]


class Board:
    __slots__ = ("me", "entries", "_version", "changed", "gone", "seen", "clock", "stale_after", "ever",
                 "_stale", "_counted_since", "_rounds", "_done", "_epochs", "_claims", "_others",
                 "_news", "_new", "_ring", "_in_ring", "_cursor")

    def __init__(self, me: int, incarnation: int = 0, stale_after: float | None = None) -> None:
        self.me = me
        # a restarted robot starts a new incarnation: its versions beat every old line
        self._version = incarnation << 24
        self.gone: set[int] = set()
        self.seen: dict[int, float] = {}          # robot -> my clock when its line last advanced
        self.clock = 0.0
        self.stale_after = stale_after            # s without a newer line: no longer counted
        self.entries: dict[int, Entry] = {}
        self.ever: set[int] = {me}                # every robot heard of and not known dead
        self.changed = True
        # which lines count: robots with a line not advanced within stale_after are in
        # _stale; the others (but me) are in _counted_since, oldest advance first
        self._stale: set[int] = set()
        self._counted_since: dict[int, float] = {}
        # census of the counted lines (mine included), for the questions
        self._rounds: dict[_Round, int] = {}               # (epoch, round, stable, more) -> lines
        self._done: dict[tuple[int, bool], int] = {}       # (epoch, done) -> lines
        self._epochs: dict[int, int] = {}                  # epoch -> lines
        self._claims: dict[int, dict[int, int]] = {}       # epoch -> {robot: role >= 0}
        # (epoch, round) of every other robot's line, counted or not (see ``ahead``)
        self._others: dict[tuple[int, int], int] = {}
        # gossip: news since my last broadcast, lines first heard lately, the rotation
        self._news: dict[int, None] = {}
        self._new: dict[int, float] = {}                   # robot -> my clock when first heard
        self._ring: list[int] = []
        self._in_ring: set[int] = set()
        self._cursor = 0
        own = Entry(me, self._version, 0, 0, False, False, -1, False)
        self.entries[me] = own
        self._count(own, 1)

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
        """Same content (the version aside): a heartbeat changes no answer."""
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
        self._news[self.me] = None
        self.changed = True

    def heartbeat(self) -> None:
        """Advance my line's version without changing it: I am still here."""
        self._version += 1
        e = self.own
        self.entries[self.me] = msgspec.structs.replace(e, version=self._version)
        self._news[self.me] = None
        self.changed = True

    def tick(self, now: float) -> None:
        """My clock moved on: lines not advanced within ``stale_after`` stop counting."""
        self.clock = now
        if self.stale_after is None:
            return
        cutoff = now - self.stale_after
        since = self._counted_since
        while since:
            r = next(iter(since))
            if since[r] >= cutoff:
                break
            del since[r]
            self._stale.add(r)
            self._count(self.entries[r], -1)

    def merge(self, lines: list[Entry]) -> None:
        entries, me = self.entries, self.me
        for e in lines:
            r = e.robot
            cur = entries.get(r)
            if cur is not None and e.version <= cur.version:
                continue                   # not news (my own line is always newest here)
            if r == me or r in self.gone:
                continue
            counted = cur is not None and r not in self._stale
            if cur is None:
                self.ever.add(r)
                self._new[r] = self.clock
                if r not in self._in_ring:
                    self._in_ring.add(r)
                    self._ring.append(r)
            elif not counted:
                self._stale.discard(r)     # heard of again: counted again
            self._replace(cur, e, counted)
            self.seen[r] = self.clock
            since = self._counted_since
            since.pop(r, None)             # re-insert: the newest advance goes last
            since[r] = self.clock
            self._news[r] = None
            self.changed = True

    def forget(self, robot: int) -> None:
        """A robot is known to be gone (its process died): stop counting it."""
        if robot != self.me:
            self.gone.add(robot)
            self.ever.discard(robot)
            e = self.entries.pop(robot, None)
            if e is not None:
                if robot in self._stale:
                    self._stale.discard(robot)
                else:
                    self._count(e, -1)
                _bump(self._others, (e.epoch, e.round), -1)
            self._counted_since.pop(robot, None)
            self._news.pop(robot, None)
            self._new.pop(robot, None)
            self.changed = True

    def readmit(self, robot: int) -> None:
        """A gone robot is back (a new process): take its lines again, any version."""
        self.gone.discard(robot)

    def lines(self) -> list[Entry]:
        """My line and every line still counted (stale ones die out)."""
        return list(self.live())

    def gossip(self) -> list[Entry]:
        """What I pass on in one broadcast (see the module's docstring)."""
        news, self._news = self._news, {}
        if len(self.entries) - len(self._stale) <= GOSSIP_FULL:
            return self.lines()
        entries, stale, me = self.entries, self._stale, self.me
        new = self._new
        cutoff = self.clock - GOSSIP_NEW_FOR
        while new:
            r = next(iter(new))
            if new[r] >= cutoff:
                break
            del new[r]
        pick = {me: None}
        for r in (*news, *new):
            if r in entries and r not in stale:
                pick[r] = None
        ring, n = self._ring, len(self._ring)
        i, taken = self._cursor, 0
        for _ in range(n):
            if taken >= GOSSIP_SLICE:
                break
            r = ring[i % n]
            i += 1
            if r not in pick and r in entries and r not in stale:
                pick[r] = None
                taken += 1
        self._cursor = i % n if n else 0
        return [entries[r] for r in pick]

    def live(self):
        """Lines still counted: mine, and those that advanced within ``stale_after``
        (robots stop counting a robot they have not heard of for a while: crashed, or cut
        off by a partition — they cannot tell which)."""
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

        A robot whose line goes stale may have crashed or may be cut off by a partition;
        nobody can tell.  Deciding only with a majority means at most one side of a
        partition goes on, so the sides cannot complete the same formation twice with
        different roles; a single crash in a team of three or more keeps a majority."""
        live = len(self.entries) - len(self._stale)
        return 2 * live > len(self.ever)

    def known(self) -> list[int]:
        return sorted(e.robot for e in self.live())

    # -- questions (over the lines still counted) --
    def all_settled(self, epoch: int, rnd: int) -> bool:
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
        return all(ep > epoch or (ep == epoch and done) for ep, done in self._done)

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

    def stale_robots(self) -> frozenset[int]:
        """Robots whose line is on the board but no longer counted."""
        return frozenset(self._stale)

    def population(self, epoch: int) -> int:
        """Robots known to be on formation ``epoch`` or later (for counting roles)."""
        return sum(c for ep, c in self._epochs.items() if ep >= epoch)

    def ahead(self, epoch: int, rnd: int) -> bool:
        """Is any other robot's line — counted or not — past round ``rnd`` of ``epoch``?"""
        return any(ep > epoch or (ep == epoch and r > rnd) for ep, r in self._others)

