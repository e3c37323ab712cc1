"""Average consensus that stays exact when messages are lost, late or duplicated.

Ratio consensus with running sums (Vaidya, Hadjicostis & Domínguez-García,
arXiv 1109.6391): every node holds a mass (value vector v, weight w).  At each step it
keeps 1/(d+1) of its mass and "sends" 1/(d+1) to each of its d out-neighbours — not as
a packet of mass, but by adding it to a running sum sigma_{i->j} and transmitting that
sum.  The receiver adds the difference to the last sum it got on that link.  A lost
packet is made up by the next one, a late or duplicated one carries a smaller or equal
sum and is ignored, so the total mass is conserved and v/w converges to the exact
average of the initial values, for any number of nodes (nobody needs to know N).

Mass is split over the receivers the sender *intends* (each link has its own sum).  A
link that drops out of them (its robot crashed, went quiet, or left range) is *parked*:
the sender takes back the mass still on it, ``sent - received`` (what it gave the link,
less what came back over it).  Summed over a dead robot's neighbours, that is every bit of
mass that ever went into or came out of it, so the survivors hold exactly their own
initial values and converge to their own average: a death costs time, not accuracy.  A
link that comes back is restored (the mass taken back is returned, the sums go on), and
the two sides' books agree again; a link cut on both sides (a partition) parks on both,
and each side holds its own values until the cut heals.
"""

from __future__ import annotations

from collections.abc import Collection


class RatioConsensus:
    __slots__ = ("value", "weight", "sent", "recv", "parked", "steps")

    def __init__(self, values: list[float], weight: float = 1.0) -> None:
        self.value = [float(v) for v in values]
        self.weight = weight
        self.sent: dict[int, list[float]] = {}     # sigma_{me->j}: value sums + [weight sum]
        self.recv: dict[int, list[float]] = {}     # last sigma_{j->me} received
        self.parked: dict[int, tuple[list[float], list[float] | None]] = {}   # cut links' books
        self.steps = 0

    @property
    def estimate(self) -> list[float]:
        w = self.weight
        if not w > 1e-300:       # all mass gone (cannot happen while a node keeps its share)
            return [0.0] * len(self.value)
        return [v / w for v in self.value]

    def step(self, out: list[int], hold: Collection[int] = ()) -> dict[int, tuple[list[float], float]]:
        """One consensus step: split the mass over ``out`` and return the running sums
        to transmit, ``{j: (values, weight)}``, one per link in ``out``.  A link not in
        ``out`` is parked, unless it is in ``hold``: its receiver has finished with these
        sums and took the mass on the link with it, so the link is left as it stands —
        neither fed nor taken back, and not sent."""
        self.steps += 1
        sent = self.sent
        if len(sent) > len(out) or self.parked:
            keep = set(out)
            for j in [j for j in sent if j not in keep and j not in hold]:
                self._park(j)
            for j in [j for j in self.parked if j in keep]:
                self._restore(j)
        share = 1.0 / (len(out) + 1)
        part = [v * share for v in self.value]
        wpart = self.weight * share
        msgs: dict[int, tuple[list[float], float]] = {}
        for j in out:
            s = sent.get(j)
            if s is None:
                s = sent[j] = [0.0] * (len(part) + 1)
            for k, p in enumerate(part):
                s[k] += p
            s[-1] += wpart
            msgs[j] = (s[:-1], s[-1])
        self.value = part
        self.weight = wpart
        return msgs

    def resend(self) -> dict[int, tuple[list[float], float]]:
        """The current running sums on every link (no new mass), for a re-broadcast."""
        return {j: (s[:-1], s[-1]) for j, s in self.sent.items()}

    def receive(self, sender: int, values: list[float], weight: float) -> bool:
        """Take a running sum from ``sender``; False when it is stale or a duplicate.  A
        sum on a parked link brings the link back (its sender is there after all)."""
        if sender in self.parked:
            self._restore(sender)
        last = self.recv.get(sender)
        if last is None:
            last_w = 0.0
            if weight <= 0.0 or len(values) != len(self.value):
                return False
            for k, v in enumerate(values):
                self.value[k] += v
        else:
            last_w = last[-1]
            if weight <= last_w or len(values) != len(self.value):
                return False
            for k, v in enumerate(values):
                self.value[k] += v - last[k]
        self.weight += weight - last_w
        self.recv[sender] = [*values, weight]
        return True

    def forget(self, j: int) -> None:
        """Link ``j``'s robot is a new process: its old one's mass is gone for good.  Take
        back what is on the link (parked, it stays taken back), and start the link afresh."""
        if j in self.sent or j in self.recv:
            self.sent.setdefault(j, [0.0] * (len(self.value) + 1))
            self._park(j)
        self.parked.pop(j, None)

    def _park(self, j: int) -> None:
        """Link ``j`` is cut: take back the mass still on it (sent over it, less received)."""
        s = self.sent.pop(j)
        r = self.recv.pop(j, None)
        self._add(s, r, 1.0)
        self.parked[j] = (s, r)

    def _restore(self, j: int) -> None:
        """Link ``j`` is back: return the mass taken back, and go on with its sums."""
        s, r = self.parked.pop(j)
        self._add(s, r, -1.0)
        self.sent[j] = s
        if r is not None:
            self.recv[j] = r

    def _add(self, s: list[float], r: list[float] | None, sign: float) -> None:
        value = self.value
        for k in range(len(value)):
            value[k] += sign * (s[k] - (r[k] if r is not None else 0.0))
        self.weight += sign * (s[-1] - (r[-1] if r is not None else 0.0))
