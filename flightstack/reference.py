"""What a task hands a controller at one instant."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from numpy.typing import NDArray

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings


@dataclass(frozen=True, eq=False)
class Reference:
    """Flat-output reference at one time.

    Attributes
    ----------
    p_W, v_W, a_W, j_W : ndarray (3,)
        Position [m] and its first three derivatives [m/s, m/s^2, m/s^3] in the world frame.
    s_W : ndarray (3,)
        Fourth derivative (snap) [m/s^4]; used only by the HC's ``analytic`` w_d_dot.
    q_WB : ndarray (4,)
        Reference attitude ``q_r`` (``[w, x, y, z]``, body -> world).
    w_B : ndarray (3,)
        Reference angular velocity ``w_r`` in the reference body frame [rad/s].
    w_dot_B : ndarray (3,)
        Its derivative [rad/s^2].
    """

    p_W: Vec
    v_W: Vec
    a_W: Vec
    j_W: Vec
    q_WB: Vec
    w_B: Vec
    w_dot_B: Vec
    s_W: Vec
