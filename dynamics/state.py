"""The vehicle state in the controller's conventions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class State:
    """Rigid-body state.

    Attributes
    ----------
    p_W : ndarray (3,)
        Position of the body origin in the world frame (ENU) [m].
    v_W : ndarray (3,)
        Velocity of the body origin in the world frame [m/s].
    q_WB : ndarray (4,)
        Attitude, Hamilton ``[w, x, y, z]``, body -> world.
    w_B : ndarray (3,)
        Angular velocity of the body in the body frame (FLU) [rad/s].
    """

    p_W: Vec
    v_W: Vec
    q_WB: Vec
    w_B: Vec

    def is_finite(self) -> bool:
        return bool(
            np.all(np.isfinite(self.p_W))
            and np.all(np.isfinite(self.v_W))
            and np.all(np.isfinite(self.q_WB))
            and np.all(np.isfinite(self.w_B))
        )

    @classmethod
    def at_rest(cls, p_W: Vec | None = None, q_WB: Vec | None = None) -> State:
        return cls(
            np.zeros(3) if p_W is None else np.asarray(p_W, dtype=float),
            np.zeros(3),
            np.array([1.0, 0.0, 0.0, 0.0]) if q_WB is None else np.asarray(q_WB, dtype=float),
            np.zeros(3),
        )
