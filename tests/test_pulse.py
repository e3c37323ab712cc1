"""The pulse's record of who is live (agents/pulse.py), kept as bit sets, against the plain
rule it implements: each robot's latest live period, live while it is one of the last k."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from formation.agents.pulse import Liveness, bits
from formation.transport.messages import Pulse


class _Latest:
    """The rule, robot by robot."""

    def __init__(self, k: int) -> None:
        self.k, self.period, self.last = k, 0, {}

    def advance(self, p: int) -> set[int]:
        self.period = p
        lapsed = {r for r, q in self.last.items() if q < p - self.k}
        for r in lapsed:
            del self.last[r]
        return lapsed

    def mark(self, robots: set[int], q: int) -> set[int]:
        if q < self.period - self.k:
            return set()
        new = set()
        for r in robots:
            last = self.last.get(r)
            if last is not None and last >= q:
                continue
            if last is None:
                new.add(r)
            self.last[r] = q
        return new


_OPS = st.lists(st.one_of(
    st.tuples(st.just("advance"), st.integers(1, 3)),
    st.tuples(st.just("mark"), st.frozensets(st.integers(1, 40), max_size=8), st.integers(0, 4)),
    st.tuples(st.just("drop"), st.integers(1, 40)),
), max_size=60)


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 4), _OPS)
def test_the_bit_sets_say_what_the_latest_period_of_each_robot_says(k: int, ops) -> None:
    live, ref = Liveness(0, 0.0), _Latest(k)
    live.k = k
    for op in ops:
        if op[0] == "advance":
            p = live.period + op[1]
            assert set(bits(live.advance(p))) == ref.advance(p)
        elif op[0] == "mark":
            q = live.period - op[2]
            assert set(bits(live.mark(sum(1 << r for r in op[1]), q))) == ref.mark(set(op[1]), q)
        else:
            live.drop(op[1])
            ref.last.pop(op[1], None)
        assert set(bits(live.live)) == set(ref.last)
        # every live robot in the set of its latest period, and in no other
        for r, q in ref.last.items():
            assert [q2 for q2, s in live.at.items() if s >> r & 1] == [q]


def test_a_neighbours_sets_bring_the_robots_new_in_them_set_by_set() -> None:
    live = Liveness(0, 10.0)
    live.k = 3
    news = list(live.merge(Pulse(10, [0, 0, 0, 0, 0], [(10, (0b1010).to_bytes(1, "little")),
                                                      (9, (0b0110).to_bytes(1, "little"))]), exclude=1))
    assert [set(bits(x)) for x in news] == [{1, 3}, {2}]      # 1 came with period 10 already
    assert live.sets[10] == 0b1011 and live.sets[9] == 0b0110
    assert list(live.merge(Pulse(10, [0] * 5, [(10, (0b1010).to_bytes(1, "little"))]), exclude=1)) == []
    assert live.fresh == {9, 10}                              # both go out in my next pulse
