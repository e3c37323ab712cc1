"""Average consensus that stays exact when messages are lost, late or duplicated.

Ratio consensus with running sums (Vaidya, Hadjicostis & Domínguez-García,
arXiv 1109.6391): every node holds a mass (value vector v, weight w).  At each step it
keeps 1/(d+1) of its mass and "sends" 1/(d+1) to each of its d out-neighbours — not as
a packet of mass, but by adding it to a running sum sigma_{i->j} and transmitting that
sum.  The receiver adds the difference to the last sum it got on that link.  A lost
packet is made up by the next one, a late or duplicated one carries a smaller or equal
sum and is ignored, so the total mass is conserved and v/w converges to the exact
average of the initial values, for any number of nodes (nobody needs to know N).

Mass is split over the receivers the sender *intends* (each link has its own sum), so a
stale neighbour list costs time, never accuracy: mass sent to a robot that is out of
range waits in the running sum until the link comes back.
"""

from __future__ import annotations


class RatioConsensus:
    __slots__ = ("value", "weight", "sent", "recv", "steps")

    def __init__(self, values: list[float]) -> None:
        self.value = [float(v) for v in values]
        self.weight = 1.0
        self.sent: dict[int, list[float]] = {}     # sigma_{me->j}: value sums + [weight sum]
        self.recv: dict[int, list[float]] = {}     # last sigma_{j->me} received
        self.steps = 0

    @property
    def estimate(self) -> list[float]:
        w = self.weight
        if not w > 1e-300:       # all mass gone (cannot happen while a node keeps its share)
            return [0.0] * len(self.value)
        return [v / w for v in self.value]

    def step(self, out: list[int]) -> dict[int, tuple[list[float], float]]:
        """One consensus step: split the mass over ``out`` and return the running sums
        to transmit, ``{j: (values, weight)}`` — for every link used in this run, not only
        ``out``: mass parked on a link that was cut (a partition, a robot that went
        quiet) reaches its receiver when the link comes back."""
        self.steps += 1
        share = 1.0 / (len(out) + 1)
        part = [v * share for v in self.value]
        wpart = self.weight * share
        msgs: dict[int, tuple[list[float], float]] = {}
        for j in out:
            s = self.sent.get(j)
            if s is None:
                s = self.sent[j] = [0.0] * (len(part) + 1)
            for k, p in enumerate(part):
                s[k] += p
            s[-1] += wpart
        for j, s in self.sent.items():
            msgs[j] = (s[:-1], s[-1])
        self.value = part
        self.weight = wpart
        return msgs

    def resend(self) -> dict[int, tuple[list[float], float]]:
        """The current running sums on every link (no new mass), for a re-broadcast."""
        return {j: (s[:-1], s[-1]) for j, s in self.sent.items()}

    def receive(self, sender: int, values: list[float], weight: float) -> bool:
        """Take a running sum from ``sender``; False when it is stale or a duplicate."""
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
