"""When is a formation complete?  The PI dynamic-consensus estimator of eq. 11.

    z' = -L z + k_z (w - z) + L eta,      eta' = -L z           (Freeman, Yang & Lynch)

w_i is 1 while robot i's task is unfinished and 0 once it is done; every z_i tracks the
average of the w's, i.e. the share of robots not yet done, without anyone knowing N.
Robot i integrates its own row with its neighbours' last received z_j, eta_j held
constant between messages.  That local system is stiff for well-connected robots, so
each call is split into sub-steps small against 1/(d_i + k_z).

The estimate alone may dip under the threshold while a robot is unfinished (the paper:
"prematurely activating the switch").  ``Switch`` therefore also asks for word, passed
hop by hop on the team board, that every robot known is done.
"""

from __future__ import annotations

import math


class PIEstimator:
    __slots__ = ("z", "eta", "k_z", "gain_p", "gain_i")

    def __init__(self, w0: float = 1.0, k_z: float = 0.5, gain_p: float = 1.0, gain_i: float = 1.0) -> None:
        self.z = float(w0)      # eq. 11: z_i(0) = w_i(0)
        self.eta = 0.0
        self.k_z = k_z
        self.gain_p = gain_p
        self.gain_i = gain_i

    def step(self, dt: float, w: float, nbr_z: list[float], nbr_eta: list[float]) -> float:
        d = len(nbr_z)
        sz, se = sum(nbr_z), sum(nbr_eta)
        kp, ki, kz = self.gain_p, self.gain_i, self.k_z
        stiff = kp * d + kz + ki * d
        n = max(1, math.ceil(dt * stiff / 0.25))
        h = dt / n
        z, eta = self.z, self.eta
        for _ in range(n):
            lz = d * z - sz                 # (L z)_i
            le = d * eta - se               # (L eta)_i
            z, eta = z + h * (-kp * lz + kz * (w - z) + ki * le), eta - h * ki * lz
        self.z, self.eta = z, eta
        return z
