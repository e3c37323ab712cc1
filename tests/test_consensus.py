"""Ratio consensus with running sums (agents/consensus.py): exact averages under loss,
delay, reordering, duplication and asynchronous starts."""

from __future__ import annotations

import heapq

import numpy as np
import pytest

from formation.agents.consensus import RatioConsensus

LOSS = 0.3


def connected_graph(rng: np.random.Generator, n: int, p: float = 0.3) -> list[list[int]]:
    """Neighbour lists of a random connected undirected graph (Erdos-Renyi, redrawn until
    connected)."""
    while True:
        a = np.triu(rng.random((n, n)) < p, 1)
        a = a | a.T
        seen, frontier = {0}, [0]
        while frontier:
            i = frontier.pop()
            for j in np.flatnonzero(a[i]).tolist():
                if j not in seen:
                    seen.add(j)
                    frontier.append(j)
        if len(seen) == n:
            return [np.flatnonzero(a[i]).tolist() for i in range(n)]


def team(rng: np.random.Generator, dim: int = 2) -> tuple[list[list[int]], np.ndarray]:
    n = int(rng.integers(5, 13))
    return connected_graph(rng, n), rng.normal(0.0, 5.0, (n, dim))


def worst_error(nodes: list[RatioConsensus], mean: np.ndarray) -> float:
    return max(float(np.abs(np.array(nd.estimate) - mean).max()) for nd in nodes)


@pytest.mark.parametrize("seed", range(8))
def test_converges_to_exact_mean_under_independent_loss(seed: int) -> None:
    rng = np.random.default_rng(seed)
    nbrs, x0 = team(rng)
    nodes = [RatioConsensus(x0[i].tolist()) for i in range(len(nbrs))]
    lost = 0
    for _ in range(1500):
        out = [nd.step(nbrs[i]) for i, nd in enumerate(nodes)]
        for i, msgs in enumerate(out):
            for j, (v, w) in msgs.items():
                if rng.random() < LOSS:
                    lost += 1
                    continue
                nodes[j].receive(i, v, w)
    assert lost > 0
    assert worst_error(nodes, x0.mean(0)) < 1e-6


@pytest.mark.parametrize("seed", range(6))
def test_converges_with_delay_reordering_duplicates_and_async_start(seed: int) -> None:
    """Every packet is lost (30 %), or delayed 1-6 steps (so reordered), and duplicated
    with probability 0.2; nodes start at different steps and miss what came before."""
    rng = np.random.default_rng(100 + seed)
    nbrs, x0 = team(rng, dim=1)
    n = len(nbrs)
    start = rng.integers(0, 40, n)
    nodes = [RatioConsensus(x0[i].tolist()) for i in range(n)]
    in_flight: list[tuple[int, int, int, int, list[float], float]] = []
    order = 0
    refused = 0
    for t in range(2000):
        while in_flight and in_flight[0][0] <= t:
            _, _, i, j, v, w = heapq.heappop(in_flight)
            if t >= start[j] and not nodes[j].receive(i, v, w):
                refused += 1
        for i, nd in enumerate(nodes):
            if t < start[i]:
                continue
            for j, (v, w) in nd.step(nbrs[i]).items():
                if rng.random() < LOSS:
                    continue
                for _ in range(2 if rng.random() < 0.2 else 1):
                    heapq.heappush(in_flight, (t + 1 + int(rng.integers(0, 6)), order, i, j, v, w))
                    order += 1
    assert refused > 0          # stale and duplicate sums did arrive, and were ignored
    assert worst_error(nodes, x0.mean(0)) < 1e-6


def _run(nodes: list[RatioConsensus | None], links, rng: np.random.Generator, steps: int) -> None:
    """``steps`` synchronous steps at 30 % loss; ``links(i)`` is node i's out-list now; a
    None node is dead (it neither sends nor receives)."""
    for _ in range(steps):
        out = {i: nd.step(links(i)) for i, nd in enumerate(nodes) if nd is not None}
        for i, msgs in out.items():
            for j, (v, w) in msgs.items():
                if nodes[j] is not None and rng.random() >= LOSS:
                    nodes[j].receive(i, v, w)


@pytest.mark.parametrize("seed", range(8))
def test_a_node_that_dies_midway_takes_no_mass_with_it(seed: int) -> None:
    """A node dies after a random number of steps, its mass part mixed into the others';
    its neighbours drop it from their out-lists (as the robot does, once it falls silent)
    and the survivors converge to the exact mean of their own initial values."""
    rng = np.random.default_rng(200 + seed)
    nbrs, x0 = team(rng)
    n = len(nbrs)
    dead = int(rng.integers(0, n))
    alive = [i for i in range(n) if i != dead]
    sub = {i: [j for j in nbrs[i] if j != dead] for i in alive}
    if not _connected(sub, alive):
        pytest.skip("the survivors' graph is cut")
    nodes: list[RatioConsensus | None] = [RatioConsensus(x0[i].tolist()) for i in range(n)]
    _run(nodes, lambda i: nbrs[i], rng, int(rng.integers(3, 30)))
    nodes[dead] = None
    _run(nodes, lambda i: sub[i], rng, 1500)
    survivors = [nodes[i] for i in alive]
    assert worst_error(survivors, x0[alive].mean(0)) < 1e-6


@pytest.mark.parametrize("seed", range(6))
def test_a_cut_that_heals_gives_the_whole_teams_mean(seed: int) -> None:
    """Half the links cut for a while on one side only or on both (a partition, a one-way
    radio fault), then back: the books of every link agree again, and every node converges
    to the mean of every node's initial values."""
    rng = np.random.default_rng(300 + seed)
    nbrs, x0 = team(rng)
    n = len(nbrs)
    cut = {(i, j) for i in range(n) for j in nbrs[i] if rng.random() < 0.5}
    one_way = seed % 2 == 1
    during = [[j for j in nbrs[i] if (i, j) not in cut and (one_way or (j, i) not in cut)] for i in range(n)]
    nodes: list[RatioConsensus | None] = [RatioConsensus(x0[i].tolist()) for i in range(n)]
    _run(nodes, lambda i: nbrs[i], rng, int(rng.integers(3, 30)))
    _run(nodes, lambda i: during[i], rng, 60)
    _run(nodes, lambda i: nbrs[i], rng, 1500)
    assert worst_error(nodes, x0.mean(0)) < 1e-6


def _connected(adj: dict[int, list[int]], nodes: list[int]) -> bool:
    seen, frontier = {nodes[0]}, [nodes[0]]
    while frontier:
        for j in adj[frontier.pop()]:
            if j not in seen:
                seen.add(j)
                frontier.append(j)
    return len(seen) == len(nodes)


def test_naive_push_sum_that_drops_lost_packets_is_biased() -> None:
    """Contrast: sending the mass itself (not running sums) loses it with the packet; the
    ratio then settles on a wrong value, where ratio consensus is exact on the same graph."""
    rng = np.random.default_rng(0)
    nbrs, x0 = team(rng, dim=1)
    n = len(nbrs)
    v, w = x0[:, 0].copy(), np.ones(n)
    nodes = [RatioConsensus(x0[i].tolist()) for i in range(n)]
    for _ in range(300):
        nv, nw = np.zeros(n), np.zeros(n)
        out = [nd.step(nbrs[i]) for i, nd in enumerate(nodes)]
        for i in range(n):
            share = 1.0 / (len(nbrs[i]) + 1)
            nv[i] += v[i] * share
            nw[i] += w[i] * share
            for j in nbrs[i]:
                if rng.random() < LOSS:         # the same packet is lost for both schemes
                    continue
                nv[j] += v[i] * share
                nw[j] += w[i] * share
                nodes[j].receive(i, *out[i][j])
        v, w = nv, nw
    mean = float(x0.mean())
    assert np.abs(v / w - mean).max() > 1e-2
    assert worst_error(nodes, np.array([mean])) < 1e-6


def test_estimate_starts_at_own_value() -> None:
    c = RatioConsensus([1.5, -2.0])
    assert c.estimate == [1.5, -2.0]
    assert c.steps == 0


def test_step_splits_mass_and_returns_running_sums() -> None:
    c = RatioConsensus([3.0])
    m1 = c.step([1, 2])
    assert c.steps == 1
    assert m1[1] == ([1.0], 1 / 3)
    assert m1[2] == ([1.0], 1 / 3)
    assert c.value == [1.0] and c.weight == pytest.approx(1 / 3)
    m2 = c.step([1])        # link 2 dropped out: parked, its 1/3 (nothing came back) taken back
    assert set(m2) == {1} and set(c.resend()) == {1}
    # 1/3 kept + 1/3 taken back = 2/3, split in two: 1/3 more on link 1, 1/3 kept
    assert m2[1][0] == [pytest.approx(2.0)] and m2[1][1] == pytest.approx(2 / 3)
    assert c.value == [pytest.approx(1.0)] and c.weight == pytest.approx(1 / 3)
    m3 = c.step([1, 2])     # link 2 is back: the mass taken back is returned, its sum goes on
    assert m3[2] == ([pytest.approx(1.0 + 0.0)], pytest.approx(1 / 3))


def test_a_held_link_is_neither_fed_nor_taken_back() -> None:
    """A receiver that has finished with these sums (gone on to its next round) took the
    mass on our link with it: the link is held — no more mass into it, none of it back,
    and no sum sent on it — so the mass left stays with the links still in use."""
    c = RatioConsensus([3.0])
    c.step([1, 2])
    m2 = c.step([1], hold=[2])
    assert set(m2) == {1} and c.sent[2] == [1.0, pytest.approx(1 / 3)] and 2 not in c.parked
    # of the 1/3 kept, half goes on link 1: nothing came back from link 2
    assert m2[1][1] == pytest.approx(1 / 3 + 1 / 6) and c.weight == pytest.approx(1 / 6)
    c.step([1], hold=[2])
    assert c.sent[2] == [1.0, pytest.approx(1 / 3)]


def test_returned_sums_are_snapshots() -> None:
    """A message already handed to the bus must not change when the node steps again."""
    c = RatioConsensus([3.0])
    v1, w1 = c.step([1])[1]
    c.step([1])
    assert v1 == [1.5] and w1 == 0.5


def test_stale_and_duplicate_sums_are_ignored() -> None:
    a, b = RatioConsensus([1.0]), RatioConsensus([3.0])
    old = a.step([1])[1]
    new = a.step([1])[1]
    assert b.receive(0, *new) is True
    before = (list(b.value), b.weight)
    assert b.receive(0, *new) is False          # duplicate
    assert b.receive(0, *old) is False          # late: smaller sum than the last one
    assert b.receive(0, *a.resend()[1]) is False   # re-broadcast of the same sum
    assert (b.value, b.weight) == before


def test_lost_packet_is_made_up_by_the_next() -> None:
    a, b = RatioConsensus([1.0]), RatioConsensus([3.0])
    a.step([1])                     # lost
    assert b.receive(0, *a.step([1])[1]) is True
    # a kept 1/4 of its mass, b got 1/2 + 1/4: total mass conserved
    assert a.weight + b.weight == pytest.approx(2.0)
    assert a.value[0] + b.value[0] == pytest.approx(4.0)


def test_malformed_sums_are_refused() -> None:
    b = RatioConsensus([3.0, 1.0])
    assert b.receive(0, [1.0], 0.5) is False        # wrong length
    assert b.receive(0, [1.0, 1.0], 0.0) is False   # no weight: nothing was ever sent
    assert b.receive(0, [1.0, 1.0], -1.0) is False
    assert (b.value, b.weight) == ([3.0, 1.0], 1.0)
    assert b.receive(0, [1.0, 1.0], 0.5) is True
    assert b.receive(0, [2.0], 1.0) is False        # wrong length after the first


def test_a_node_that_restarts_as_a_new_process_joins_afresh() -> None:
    """A node dies midway and comes back as a new process with a new value: its old
    links' books are forgotten (``forget``: the old mass is gone, the links start from
    zero), and every node converges to the mean of the survivors' initial values and the
    new process's."""
    rng = np.random.default_rng(7)
    nbrs, x0 = team(rng)
    n = len(nbrs)
    nodes: list[RatioConsensus | None] = [RatioConsensus(x0[i].tolist()) for i in range(n)]
    _run(nodes, lambda i: nbrs[i], rng, 20)
    nodes[0] = None
    _run(nodes, lambda i: [j for j in nbrs[i] if j != 0], rng, 10)
    for j in nbrs[0]:
        nodes[j].forget(0)
    new = rng.normal(0.0, 5.0, x0.shape[1])
    nodes[0] = RatioConsensus(new.tolist())
    _run(nodes, lambda i: nbrs[i], rng, 1500)
    want = (x0[1:].sum(0) + new) / n
    assert worst_error(nodes, want) < 1e-6
