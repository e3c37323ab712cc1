"""What a formation-switching robot holds for one formation (agents/robot.py): one object
from the moment it begins agreeing on the formation, replaced at the switch to the next.

* ``agreement``: the consensus on where the formation goes (agents/agreement.py);
* ``placement``, ``origin`` and ``revision``: the agreed (or adopted) placement, once
  known, and whether it was moved onto a body;
* ``roles``: my role on its points and my task (agents/roles.py);
* ``completion``: eq. 11 on this formation (agents/team.py).
"""

from __future__ import annotations

from dataclasses import dataclass

from formation.agents.agreement import Agreement
from formation.agents.board import Board
from formation.agents.bodies import Bodies
from formation.agents.config import RobotConfig
from formation.agents.roles import Roles
from formation.agents.team import Completion, Outbox


@dataclass(slots=True, eq=False)
class Epoch:
    k: int                                  # the formation's index
    template: list[list[float]]             # its points, in the template's frame
    agreement: Agreement
    roles: Roles
    completion: Completion
    placement: tuple[float, float, float, float] | None = None     # centroid and axis, once known
    origin: int = -1                        # lowest robot id whose placement this is, -1 = none
    revised_at: float = 0.0                 # my clock when I learnt of a move onto a body

    @property
    def revision(self) -> int:
        """1: the placement was moved onto a body (agents/robot.py, ``_revise``), which my
        roles know as ``moved``; 0: as agreed."""
        return 1 if self.roles.moved else 0

    def beaten_by(self, revision: int, origin: int) -> bool:
        """Does a placement of ``origin`` at ``revision`` replace mine?  A revision beats
        the placement it moves; of two of the same revision the lower origin wins."""
        if self.origin < 0:
            return True
        return revision > self.revision or (revision == self.revision and origin < self.origin)


    @classmethod
    def begin(cls, me: int, k: int, cfg: RobotConfig, snapshot: tuple[float, float], board: Board,
              bodies: Bodies, out: Outbox) -> Epoch:
        """Formation ``k``, as I begin agreeing on it standing at ``snapshot``."""
        template = [list(p) for p in cfg.formations[k][1]]
        return cls(k, template, Agreement(me, k, cfg, template, snapshot, board),
                   Roles(me, k, cfg, board, bodies, out), Completion(cfg.k_z))
