"""Monte Carlo study: how often does eq. 11 alone switch too early, and what does the board cost?

Robots decide that a formation is complete with the PI dynamic-consensus estimator of the
paper's eq. 11 (Section IV-C; Freeman, Yang & Lynch):

    z' = -L z + k_z (w - z) + L eta,      eta' = -L z

where w_i = 1 while robot i is unfinished and 0 once it is done, so every z_i tracks the
share of robots not yet done; the paper switches when z_i < threshold.  The estimate has
transients, and it can dip under the threshold while a robot is still unfinished (the
paper's "prematurely activating the switch").  Our robots therefore switch only when
z_i < threshold AND the team board (``agents.board.Board``, versioned per-robot lines
gossiped hop by hop) says every known robot is done for this formation.

Each trial draws n robots uniformly in a ``side`` x ``side`` square, redrawn until the disk
graph (distance < ``radio_range``) is connected, and a done time per robot uniform in
``done_window``.  It then runs in discrete time at ``rate`` Hz.  At tick k (t = k / rate)
every robot i

1. sets w_i = 0 and writes ``done`` on its own board line once t >= its done time;
2. takes what its neighbours broadcast at tick k - 1 -- z_j, eta_j and the board lines --
   each message lost with probability ``loss`` (one draw per directed link and tick, the
   same draw for estimate and board, as both travel in one ``State``); a lost message
   leaves the last received z_j, eta_j in place (before anything arrives: the known
   initial z_j = 1, eta_j = 0);
3. merges the received board lines and calls ``PIEstimator.step(dt, w_i, nbr_z, nbr_eta)``
   (the class of agents/sequencing.py, which sub-steps for stiffness; ``euler=True``
   uses plain forward Euler, one step per tick, the setup of the original measurement);
4. records the first tick with z_i < threshold (the *estimate-only* switch) and the first
   tick with z_i < threshold and ``board.all_done(0)`` (the *confirmed* switch).

Switching does not feed back into the dynamics (the study only records the first times),
so one simulation yields both switch rules.  A switch is *early* if it comes before the
last robot's done time; its lead is by how much.  A trial runs until every robot has both
switch times and every board knows the whole team, or until the last done time plus
``margin``, whichever is first; stopping once everything is recorded changes no number.

The confirmed rule is counted like the other, not assumed safe: it is safe only once each
board knows every robot, and the study also reports how long that took at worst.
Positions, done times and loss draws come from one ``numpy`` Generator per trial, spawned
from ``np.random.SeedSequence(seed)`` and drawn in that order, so the runs are
deterministic and runs that differ only in ``loss`` or the integrator see the same graphs
and done times.

    formation sequencing-study --both --loss 0 0.3 --json out.json
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

import numpy as np

from formation.agents.board import Board
from formation.agents.sequencing import PIEstimator


class EulerPIEstimator(PIEstimator):
    """Eq. 11 by plain forward Euler, one step per call (no sub-steps for stiffness)."""

    __slots__ = ()

    def step(self, dt: float, w: float, nbr_z: list[float], nbr_eta: list[float]) -> float:
        d = len(nbr_z)
        sz, se = sum(nbr_z), sum(nbr_eta)
        kp, ki, kz = self.gain_p, self.gain_i, self.k_z
        z, eta = self.z, self.eta
        lz = d * z - sz
        le = d * eta - se
        self.z, self.eta = z + dt * (-kp * lz + kz * (w - z) + ki * le), eta - dt * ki * lz
        return self.z


def connected_graph(rng: np.random.Generator, n: int, radio_range: float,
                    side: float) -> tuple[np.ndarray, list[list[int]]]:
    """Uniform positions in the square, redrawn until the disk graph is connected."""
    while True:
        pos = rng.uniform(0.0, side, size=(n, 2))
        dist = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
        adj = (dist < radio_range) & ~np.eye(n, dtype=bool)
        nbrs = [np.flatnonzero(adj[i]).tolist() for i in range(n)]
        seen = {0}
        stack = [0]
        while stack:
            for j in nbrs[stack.pop()]:
                if j not in seen:
                    seen.add(j)
                    stack.append(j)
        if len(seen) == n:
            return pos, nbrs


def run_trial(rng: np.random.Generator, n: int, radio_range: float, side: float, rate: float,
              k_z: float, threshold: float, done_window: tuple[float, float], loss: float,
              margin: float, euler: bool, stop_early: bool = True) -> dict[str, Any]:
    """One trial; returns done times and both switch times per robot (None: never).

    ``stop_early=False`` runs the full last done time + ``margin`` (same result, slower)."""
    _, nbrs = connected_graph(rng, n, radio_range, side)
    done_t: list[float] = rng.uniform(done_window[0], done_window[1], size=n).tolist()
    t_last = max(done_t)
    dt = 1.0 / rate
    ticks = int(math.ceil((t_last + margin) * rate))
    links = sum(len(nb) for nb in nbrs)
    # delivered[k - 1][l]: the message on directed link l (receiver-major order) at tick k arrived
    delivered: list[list[bool]] | None = None
    if loss > 0.0:
        delivered = (rng.random((ticks, links)) >= loss).tolist()

    est_cls = EulerPIEstimator if euler else PIEstimator
    ests = [est_cls(1.0, k_z) for _ in range(n)]
    boards = [Board(i) for i in range(n)]
    zp, ep = [1.0] * n, [0.0] * n              # what each robot broadcast at the previous tick
    zn, en = [1.0] * n, [0.0] * n
    snap = [b.lines() for b in boards]         # board lines broadcast at the previous tick
    gen = [0] * n                              # bumped whenever a robot's board changes
    for b in boards:
        b.changed = False
    rz = [[1.0] * len(nb) for nb in nbrs]      # last received z_j, eta_j, board generation
    re = [[0.0] * len(nb) for nb in nbrs]
    rgen = [[-1] * len(nb) for nb in nbrs]
    done = [False] * n
    est_sw: list[float | None] = [None] * n
    conf_sw: list[float | None] = [None] * n
    full_t: float | None = None
    pending = 2 * n                            # switch times still unrecorded
    rng_n = range(n)

    for k in range(1, ticks + 1):
        t = k / rate
        row = delivered[k - 1] if delivered is not None else None
        l0 = 0
        for i in rng_n:
            board = boards[i]
            if not done[i] and t >= done_t[i]:
                done[i] = True
                board.set_own(epoch=0, done=True)
            nb = nbrs[i]
            rzi, rei, rgi = rz[i], re[i], rgen[i]
            if row is None:
                for m, j in enumerate(nb):
                    rzi[m] = zp[j]
                    rei[m] = ep[j]
                    if rgi[m] != gen[j]:
                        rgi[m] = gen[j]
                        board.merge(snap[j])
            else:
                for m, j in enumerate(nb):
                    if row[l0 + m]:
                        rzi[m] = zp[j]
                        rei[m] = ep[j]
                        if rgi[m] != gen[j]:
                            rgi[m] = gen[j]
                            board.merge(snap[j])
            l0 += len(nb)
            est = ests[i]
            z = est.step(dt, 0.0 if done[i] else 1.0, rzi, rei)
            zn[i] = z
            en[i] = est.eta
            if z < threshold:
                if est_sw[i] is None:
                    est_sw[i] = t
                    pending -= 1
                if conf_sw[i] is None and board.all_done(0):
                    conf_sw[i] = t
                    pending -= 1
        zp, zn = zn, zp
        ep, en = en, ep
        for j in rng_n:
            b = boards[j]
            if b.changed:
                b.changed = False
                gen[j] += 1
                snap[j] = b.lines()
        if full_t is None and all(len(b.entries) == n for b in boards):
            full_t = t
        if stop_early and pending == 0 and full_t is not None:
            break

    return {"done": done_t, "last_done": t_last, "estimate": est_sw, "confirmed": conf_sw,
            "board_full": full_t, "degrees": [len(nb) for nb in nbrs]}


def _summary(trials: list[dict[str, Any]], key: str) -> dict[str, Any]:
    early_trials = 0
    early_switches = 0
    max_lead = 0.0
    delays: list[float] = []
    team_delays: list[float] = []
    never = 0
    for tr in trials:
        last = tr["last_done"]
        times = tr[key]
        switched = [s for s in times if s is not None]
        never += len(times) - len(switched)
        leads = [last - s for s in switched if s < last]
        if leads:
            early_trials += 1
            early_switches += len(leads)
            max_lead = max(max_lead, max(leads))
        delays.extend(s - last for s in switched)
        if len(switched) == len(times):
            team_delays.append(max(switched) - last)
    return {
        "early_trials": early_trials,
        "early_share": early_trials / len(trials) if trials else 0.0,
        "early_switches": early_switches,          # robot-trials that switched early
        "max_lead": max_lead,                       # s before the last robot was done
        "mean_delay": float(np.mean(delays)) if delays else math.nan,    # switch - last done, s
        "max_delay": float(np.max(delays)) if delays else math.nan,
        "mean_team_delay": float(np.mean(team_delays)) if team_delays else math.nan,  # last switch
        "never": never,                             # robot-trials with no switch within the margin
    }


def study(trials: int = 500, n: int = 6, radio_range: float = 1.2, side: float = 2.0,
          rate: float = 25.0, k_z: float = 0.5, threshold: float = 0.1,
          done_window: tuple[float, float] = (5.0, 30.0), loss: float = 0.0, seed: int = 0,
          euler: bool = False, margin: float = 20.0, keep_trials: bool = False) -> dict[str, Any]:
    """Run the Monte Carlo study; see the module docstring.  Deterministic in its arguments."""
    seqs = np.random.SeedSequence(seed).spawn(trials)
    results = [run_trial(np.random.default_rng(s), n, radio_range, side, rate, k_z, threshold,
                         (float(done_window[0]), float(done_window[1])), loss, margin, euler)
               for s in seqs]
    full = [tr["board_full"] for tr in results]
    out: dict[str, Any] = {
        "params": {"trials": trials, "n": n, "radio_range": radio_range, "side": side, "rate": rate,
                   "k_z": k_z, "threshold": threshold, "done_window": list(done_window), "loss": loss,
                   "seed": seed, "integrator": "euler" if euler else "substep", "margin": margin},
        "estimate_only": _summary(results, "estimate"),
        "confirmed": _summary(results, "confirmed"),
        # worst time (s from start) until every board knew the whole team; None: not within the run
        "board_full_max": None if any(f is None for f in full) else max(full, default=0.0),
        "mean_last_done": float(np.mean([tr["last_done"] for tr in results])) if results else math.nan,
    }
    if keep_trials:
        out["trials"] = results
    return out


def _table(runs: list[dict[str, Any]]) -> str:
    head = (f"{'integrator':<10} {'loss':>5} {'rule':<9} {'early':>9} {'share':>7} {'max lead':>9} "
            f"{'mean delay':>10} {'max delay':>9} {'team delay':>10} {'never':>5}")
    lines = [head, "-" * len(head)]
    for r in runs:
        p = r["params"]
        for rule, key in (("estimate", "estimate_only"), ("confirmed", "confirmed")):
            s = r[key]
            lines.append(
                f"{p['integrator']:<10} {p['loss']:>5.2f} {rule:<9} "
                f"{s['early_trials']:>4}/{p['trials']:<4} {100 * s['early_share']:>6.1f}% "
                f"{s['max_lead']:>8.2f}s {s['mean_delay']:>9.2f}s {s['max_delay']:>8.2f}s "
                f"{s['mean_team_delay']:>9.2f}s {s['never']:>5}")
    return "\n".join(lines)


def run(args) -> int:
    """``formation sequencing-study``: the table, and the per-trial records with --json."""
    integrators = [False, True] if args.both else [args.euler]
    runs: list[dict[str, Any]] = []
    for euler in integrators:
        for loss in args.loss:
            t0 = time.perf_counter()
            r = study(trials=args.trials, n=args.n, radio_range=args.radio_range, side=args.side,
                      rate=args.rate, k_z=args.kz, threshold=args.threshold,
                      done_window=tuple(args.done_window), loss=loss, seed=args.seed, euler=euler,
                      margin=args.margin, keep_trials=args.json is not None)
            r["wall_s"] = time.perf_counter() - t0
            runs.append(r)
    print(_table(runs))
    for r in runs:
        p = r["params"]
        print(f"{p['integrator']}, loss {p['loss']:.2f}: {r['wall_s']:.1f} s wall; every board knew the "
              f"team by t = {r['board_full_max']} s at worst; mean last done {r['mean_last_done']:.2f} s")
    print("delay = switch time - last robot's done time (negative: early); team delay: until the "
          "last robot switched")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"runs": runs}, f, indent=1)
    return 0
