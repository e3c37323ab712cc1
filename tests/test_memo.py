"""The bounded memo tables (agents/memo.py) that robots of one process share."""

from __future__ import annotations

from formation.agents.memo import remember


def test_a_memo_stays_bounded_and_keeps_the_newest_answers() -> None:
    table: dict[int, int] = {}
    for k in range(10_000):
        assert remember(table, k, k * k, 64) == k * k
        assert len(table) <= 64
        assert table[k] == k * k                     # the answer just given is kept
    assert list(table) == sorted(table)              # the oldest went first
    assert set(range(10_000 - 48, 10_000)) <= table.keys()
