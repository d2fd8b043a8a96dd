"""The vehicle state in the controller's conventions."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings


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
        # NaN and inf propagate through a sum, so one scalar test covers all 13 numbers.
        total = float(self.p_W.sum() + self.v_W.sum() + self.q_WB.sum() + self.w_B.sum())
        return math.isfinite(total)

    @classmethod
    def at_rest(cls, p_W: Vec | None = None, q_WB: Vec | None = None) -> State:
        return cls(
            np.zeros(3) if p_W is None else np.asarray(p_W, dtype=float),
            np.zeros(3),
            np.array([1.0, 0.0, 0.0, 0.0]) if q_WB is None else np.asarray(q_WB, dtype=float),
            np.zeros(3),
        )
