"""Wind: a constant mean wind plus Dryden turbulence (MIL-F-8785C, low altitude).

The turbulence is the output of the Dryden shaping filters driven by seeded unit white noise,
in a frame aligned with the mean wind (u along it, v across, w vertical), rotated into the
world frame.  Low-altitude model (MIL-F-8785C; also MIL-HDBK-1797), altitude ``h`` in feet,
clamped to the model's lower limit of 10 ft:

* ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``, where
  ``W20`` is the wind speed at 20 ft: 15 knots (light), 30 (moderate), 45 (severe);
* ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``;
* ``H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u/V) s)``,
  ``H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v/V) s) / (1 + (L_v/V) s)^2``, and
  ``H_w`` the same form with ``sigma_w``, ``L_w``.

``V`` is the speed at which the frozen turbulence field passes the vehicle; a multirotor
barely moves, so it is the mean wind speed, and at least 1 m/s so that calm air still has
finite correlation times (a documented choice: the specification is written for aircraft).
The spectra ``|H(j w)|^2`` are one-sided in ``w`` (they integrate to ``sigma^2`` over
``[0, inf)``), so the driving white noise has two-sided intensity ``pi``; the filters are
discretised with a zero-order hold on a noise sample of variance ``pi/dt``, which gives the
discrete output the continuous filter's variance ``sigma^2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.kernels import wind_steps

Vec = NDArray[Any]

FT = 0.3048
KNOT = 0.514444
W20_KNOTS = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
TURBULENCE_LEVELS = tuple(W20_KNOTS)
MIN_ALTITUDE_FT = 10.0
MIN_ADVECTION_M_S = 1.0


@dataclass(frozen=True)
class WindConfig:
    """Mean wind in the world frame (ENU) [m/s], turbulence level, reference altitude."""

    mean_W_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: str = "none"
    altitude_m: float = 2.0

    def __post_init__(self) -> None:
        mean = tuple(float(x) for x in self.mean_W_m_s)
        if len(mean) != 3 or not all(math.isfinite(x) for x in mean):
            raise ValueError(f"mean_W_m_s must be three finite numbers, got {self.mean_W_m_s!r}")
        object.__setattr__(self, "mean_W_m_s", mean)
        if self.turbulence not in W20_KNOTS:
            raise ValueError(
                f"turbulence must be one of {TURBULENCE_LEVELS}, got {self.turbulence!r}"
            )
        if not (math.isfinite(self.altitude_m) and self.altitude_m >= 0):
            raise ValueError(f"altitude_m must be >= 0, got {self.altitude_m!r}")

    @property
    def active(self) -> bool:
        return self.turbulence != "none" or any(self.mean_W_m_s)


def dryden_parameters(turbulence: str, altitude_m: float) -> tuple[Vec, Vec]:
    """``(sigma_uvw [m/s], L_uvw [m])`` of the low-altitude Dryden model."""
    h = max(altitude_m / FT, MIN_ALTITUDE_FT)
    sigma_w = 0.1 * W20_KNOTS[turbulence] * KNOT
    k = 0.177 + 0.000823 * h
    sigma_uv = sigma_w / k**0.4
    L_uv = h / k**1.2 * FT
    return np.array([sigma_uv, sigma_uv, sigma_w]), np.array([L_uv, L_uv, h * FT])


def dryden_filters(sigma: Vec, L: Vec, V: float) -> list[tuple[list[float], list[float]]]:
    """Continuous transfer functions ``(num, den)`` of the u, v, w shaping filters."""
    out = []
    T = L / V
    out.append(([sigma[0] * math.sqrt(2 * L[0] / (math.pi * V))], [T[0], 1.0]))
    for i in (1, 2):
        gain = sigma[i] * math.sqrt(L[i] / (math.pi * V))
        num = [gain * math.sqrt(3.0) * T[i], gain]
        den = [T[i] ** 2, 2 * T[i], 1.0]
        out.append((num, den))
    return out


class Wind:
    """Wind at the vehicle, advanced once per physics step; noise from its own generator."""

    def __init__(self, config: WindConfig, dt_s: float, rng: np.random.Generator) -> None:
        self.config = config
        self.dt = dt_s
        self.rng = rng
        mean = np.array(config.mean_W_m_s)
        self.mean_W = mean
        speed = float(np.hypot(mean[0], mean[1]))
        # turbulence frame: u along the horizontal mean wind (east if calm), w up
        heading = math.atan2(mean[1], mean[0]) if speed > 0 else 0.0
        c, s = math.cos(heading), math.sin(heading)
        self.R_WT = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self._systems = []
        if config.turbulence != "none":
            sigma, L = dryden_parameters(config.turbulence, config.altitude_m)
            V = max(float(np.linalg.norm(mean)), MIN_ADVECTION_M_S)
            for num, den in dryden_filters(sigma, L, V):
                import scipy.signal  # here: 0.7 s to import, paid only by turbulent flights

                A, B, C, D, _ = scipy.signal.cont2discrete(
                    scipy.signal.tf2ss(num, den), dt_s, method="zoh"
                )
                self._systems.append([A, B, C, D, np.zeros(A.shape[0])])
            # start in the stationary distribution rather than at zero
            for sys_ in self._systems:
                sys_[4] = self._stationary_sample(sys_)
        self.turbulence_T = np.zeros(3)
        self._packed: tuple[Vec, ...] | None = None

    def _stationary_sample(self, sys_: list) -> Vec:
        import scipy.linalg  # here, with scipy.signal: paid only by turbulent flights

        A, B = sys_[0], sys_[1]
        Q = scipy.linalg.solve_discrete_lyapunov(A, (B @ B.T) * (math.pi / self.dt))
        return self.rng.multivariate_normal(np.zeros(A.shape[0]), Q)

    def step(self) -> Vec:
        """The wind [m/s, world frame] over the next step."""
        return self.steps(1)[0]

    def steps(self, n: int) -> Vec:
        """The wind [m/s, world frame] over the next ``n`` steps, one row each: the same
        numbers as ``n`` calls of :meth:`step` (one noise draw, one kernel call)."""
        if not self._systems:
            return np.tile(self.mean_W, (n, 1))
        if self._packed is None:
            self._packed = _pack(self._systems)
        A, B, C, D, x = self._packed
        noise = self.rng.standard_normal((n, 3)) * math.sqrt(math.pi / self.dt)
        out = wind_steps(self.mean_W, self.R_WT, A, B, C, D, x, noise)
        self.turbulence_T = self.R_WT.T @ (out[-1] - self.mean_W)
        return out


def _pack(systems: list) -> tuple[Vec, ...]:
    """The three filters' discrete state spaces in arrays zero-padded to the largest order
    (the padding adds exact zeros); the states are the kernel's to advance."""
    m = max(sys_[0].shape[0] for sys_ in systems)
    A, B, C = np.zeros((3, m, m)), np.zeros((3, m)), np.zeros((3, m))
    D, x = np.zeros(3), np.zeros((3, m))
    for i, (a, b, c, d, x0) in enumerate(systems):
        k = a.shape[0]
        A[i, :k, :k], B[i, :k], C[i, :k], D[i], x[i, :k] = a, b[:, 0], c[0], d[0, 0], x0
    return A, B, C, D, x
