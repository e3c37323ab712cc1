"""The team's starts on the board (agents/board.py): gathered, agreed, read.  No bus, no clock.

Both robots that assign roles from the whole team's view use it: the switching robot
with ``view = "team"`` (agents/agreement.py, agents/roles.py), and the path-following
robot on its first formation (agents/path_robot.py).  Each robot writes where it stood
as it began formation k on its own board line (``Entry.start`` = (k, x, y)); lines
travel hop by hop, so every robot's start reaches every board of a connected team.

* ``gathered``: my line may say "settled" (``stable``, round 0) once the line of every
  radio neighbour has come with its start for formation k.
* ``agreed``: every robot I count has said so, and I count a majority.  In a connected
  team that means every robot is on my board: a robot's "settled" line goes out in a
  broadcast that carries the lines of its neighbours too (it heard them before it
  settled), so a robot whose line I lack is the neighbour of one whose "settled" I
  cannot have — by induction over the hops, nobody is missing (and a live robot of the
  pulse without a line answers "no": ``Board.all_settled``).
* ``view``: where every robot on the board stood (mine included), in id order — the
  same input, in the same order, on every board that agrees: the same Hungarian, the
  same floats, one optimal assignment and no conflict.
"""

from __future__ import annotations

from collections.abc import Iterable

from formation.agents.board import Board

Pos = tuple[float, float]


def post(board: Board, epoch: int, xy: Pos, **fields: int | bool) -> None:
    """My start of formation ``epoch`` on my line (round 0, not settled yet), with ``fields``."""
    board.set_own(epoch=epoch, round=0, stable=False, more=False, start=(epoch, *xy), **fields)


def gathered(board: Board, epoch: int, nbrs: Iterable[int]) -> bool:
    """Has the line of every robot of ``nbrs`` come with its start of formation ``epoch``?"""
    entries = board.entries
    return all((e := entries.get(j)) is not None and e.start is not None and e.start[0] == epoch for j in nbrs)


def settle(board: Board, epoch: int, nbrs: Iterable[int]) -> None:
    """My line says "settled" once my radio neighbours' starts are in (``gathered``)."""
    if not board.own.stable and gathered(board, epoch, nbrs):
        board.set_own(stable=True, more=False)


def agreed(board: Board, epoch: int, moved_on: bool = False) -> bool:
    """Every robot I count has its neighbours' starts (or the team has moved past
    formation ``epoch``'s gathering: ``moved_on``), mine too, and I count a majority."""
    return board.own.stable and (board.all_settled(epoch, 0) or moved_on) and board.quorum()


def view(board: Board, epoch: int, me: int, mine: Pos) -> dict[int, Pos]:
    """Where every robot whose line I count stood as it began formation ``epoch``, mine
    (``mine``) included, in id order: robots with the same view then solve the same
    problem on the same floats (and a memoised solution is asked once)."""
    known = {e.robot: (e.start[1], e.start[2]) for e in board.live()
             if e.start is not None and e.start[0] == epoch}
    known[me] = mine
    return dict(sorted(known.items()))
