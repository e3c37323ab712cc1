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
"""

from __future__ import annotations

from transport.messages import Entry


class Board:
    __slots__ = ("me", "entries", "_version", "changed", "gone", "seen", "clock", "stale_after", "ever")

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
        self.entries[me] = Entry(me, self._version, 0, 0, False, False, -1, False)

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
        self.entries[self.me] = Entry(**new)
        self.changed = True

    def heartbeat(self) -> None:
        """Advance my line's version without changing it: I am still here."""
        self._version += 1
        e = self.own
        self.entries[self.me] = Entry(e.robot, self._version, e.epoch, e.round, e.stable, e.more, e.role, e.done)
        self.changed = True

    def tick(self, now: float) -> None:
        self.clock = now

    def merge(self, lines: list[Entry]) -> None:
        for e in lines:
            if e.robot == self.me or e.robot in self.gone:
                continue
            cur = self.entries.get(e.robot)
            if cur is None or e.version > cur.version:
                if cur is None:
                    self.ever.add(e.robot)
                self.entries[e.robot] = e
                self.seen[e.robot] = self.clock
                self.changed = True

    def forget(self, robot: int) -> None:
        """A robot is known to be gone (its process died): stop counting it."""
        if robot != self.me:
            self.gone.add(robot)
            self.ever.discard(robot)
            self.entries.pop(robot, None)
            self.changed = True

    def readmit(self, robot: int) -> None:
        """A gone robot is back (a new process): take its lines again, any version."""
        self.gone.discard(robot)

    def lines(self) -> list[Entry]:
        """What I pass on: my line and every line still counted (stale ones die out)."""
        return list(self.live())

    def live(self):
        """Lines still counted: mine, and those that advanced within ``stale_after``
        (robots stop counting a robot they have not heard of for a while: crashed, or cut
        off by a partition — they cannot tell which)."""
        if self.stale_after is None:
            yield from self.entries.values()
            return
        cutoff = self.clock - self.stale_after
        seen, me = self.seen, self.me
        for r, e in self.entries.items():
            if r == me or seen.get(r, self.clock) >= cutoff:
                yield e

    def quorum(self) -> bool:
        """Do I count a strict majority of the robots I have ever known as live?

        A robot whose line goes stale may have crashed or may be cut off by a partition;
        nobody can tell.  Deciding only with a majority means at most one side of a
        partition goes on, so the sides cannot complete the same formation twice with
        different roles; a single crash in a team of three or more keeps a majority."""
        live = sum(1 for _ in self.live())
        return 2 * live > len(self.ever)

    def known(self) -> list[int]:
        return sorted(e.robot for e in self.live())

    # -- questions (over the lines still counted) --
    def all_settled(self, epoch: int, rnd: int) -> bool:
        for e in self.live():
            if e.epoch > epoch:
                continue
            if e.epoch < epoch or e.round < rnd or (e.round == rnd and not e.stable):
                return False
        return True

    def wants_more(self, epoch: int, rnd: int) -> bool:
        """Does any robot want another power iteration after round ``rnd``?"""
        return any(e.epoch == epoch and (e.round > rnd or (e.round == rnd and e.more)) for e in self.live())

    def all_done(self, epoch: int) -> bool:
        return all(e.epoch > epoch or (e.epoch == epoch and e.done) for e in self.live())

    def claims(self, epoch: int) -> dict[int, int]:
        """robot -> claimed role, for robots on formation ``epoch`` that claim one."""
        return {e.robot: e.role for e in self.live() if e.epoch == epoch and e.role >= 0}

    def population(self, epoch: int) -> int:
        """Robots known to be on formation ``epoch`` or later (for counting roles)."""
        return sum(1 for e in self.live() if e.epoch >= epoch)
