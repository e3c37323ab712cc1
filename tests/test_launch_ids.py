"""Which robots a process hosts (tools/launch/ids.py): ``--ids`` read and written, and the
team spread over ``--procs`` processes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation.scenarios.load import from_dict
from formation.tools.launch.ids import ids_text, parse_ids, process_groups, spread
from formation.tools.study.bench import variant_scenario


@pytest.mark.parametrize(("text", "ids"), [("0-24", list(range(25))), ("0,3,5-7", [0, 3, 5, 6, 7]),
                                           ("7", [7]), (" 2 , 0-1 ", [0, 1, 2]), ("4-4", [4])])
def test_ids_and_ranges(text: str, ids: list[int]) -> None:
    assert parse_ids(text, 25) == ids


@pytest.mark.parametrize(("text", "says"), [
    ("", "is empty"), ("  ", "is empty"), ("0,,2", "'' is not an id or a range"), ("a", "'a' is not"),
    ("1-", "'1-' is not"), ("-3", "'-3' is not"), ("1.5", "'1.5' is not"), ("0-2-4", "'0-2-4' is not"),
    ("5-3", "the range 5-3 runs backwards"), ("25", "robot 25 is not a robot of sc (0..24)"),
    ("20-30", "robot 30 is not a robot of sc"), ("1,0-2", "robot 1 is given twice")])
def test_bad_ids_are_one_line(text: str, says: str) -> None:
    with pytest.raises(ValueError) as err:
        parse_ids(text, 25, "sc")
    assert says in str(err.value) and "\n" not in str(err.value)


@given(st.sets(st.integers(0, 60), min_size=1))
def test_ids_text_reads_back(ids: set[int]) -> None:
    text = ids_text(sorted(ids))
    assert parse_ids(text, 61) == sorted(ids)
    assert len(text.split(",")) == sum(1 for i in ids if i - 1 not in ids)      # one part per run


def test_spread_cuts_the_team_where_it_starts() -> None:
    rng = np.random.default_rng(3)
    xy = np.column_stack([rng.uniform(0, 8, 25), rng.uniform(0, 2, 25)])      # wide: cut along x
    groups = spread(xy, 4)
    assert sorted(i for g in groups for i in g) == list(range(25))
    assert sorted(len(g) for g in groups) == [6, 6, 6, 7]
    spans = [(xy[g, 0].min(), xy[g, 0].max()) for g in groups]
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:]))                # strips, left to right
    assert spread(xy, 4) == groups                                            # deterministic
    assert spread(xy, 1) == [list(range(25))] and spread(xy, 25) == [[i] for i in sorted(
        range(25), key=lambda i: xy[i, 0])]


def test_a_robot_that_crashes_restarts_or_stalls_gets_a_process_of_its_own() -> None:
    xy = np.column_stack([np.arange(6.0), np.zeros(6)])
    assert spread(xy, 3, {1, 4}) == [[1], [4], [0, 2, 3, 5]]
    with pytest.raises(ValueError, match="at least 3: robots 1,4 crash, restart or stall"):
        spread(xy, 2, {1, 4})
    for procs in (0, 7):
        with pytest.raises(ValueError, match=r"expected 1\.\.6"):
            spread(xy, procs)


def test_process_groups_of_a_scenario() -> None:
    sc = from_dict(variant_scenario(12, "paper", 1))
    assert process_groups(sc, None, None) == [[i] for i in range(12)]
    groups = process_groups(sc, 1, 3)
    assert len(groups) == 3 and sorted(i for g in groups for i in g) == list(range(12))
    assert process_groups(sc, 1, 3) == groups
