"""Detecting a lost rotor: from the motion (the wrench residual) and from ESC telemetry.

**From the motion.**  The vehicle's momentum obeys ``m v' = R F u + m g + f_ext`` (world) and
``J w' = M u - w x J w + tau_ext`` (body).  With ``u`` the command the rotors should be
giving (the controller's, through the same motor lag and limits as the plant's: the detector
models the actuators it is told of), the residual ``r = [R^T (m v' - m g) - F u; J w' + w x J w
- M u]`` is the wrench nobody commanded.  ``v'`` and ``w'`` come from consecutive samples,
low-passed with the time constant ``tau_s`` (the discrete form of a momentum observer: no
second derivative of a noisy position, and the filter sets the detection delay).  Because
``A = [F; M]`` of a fully actuated vehicle is invertible, the residual maps to one thrust
deficit per rotor, ``d = -A^-1 r``, and ``d_i / u_i`` is the share of rotor i's thrust that is
missing.  A rotor counts as lost when its share passes ``loss_share`` and stands out from the
others' (the median) by ``margin`` for ``hold_s``: a lost rotor misses its own thrust, while a
heavier vehicle, wind or an unmodelled drag spread their residual over every rotor.  A rotor
commanded below ``min_share`` of the hover command tells nothing and is not judged.

**From ESC telemetry** (:class:`EscDetector`): as PX4 v1.14's ``FailureDetector::
updateMotorStatus`` (``commander/failure_detector/FailureDetector.cpp``), a motor whose ESC
telemetry stops (300 ms) is failed; here also one whose rpm stays below ``rpm_share`` of the
rpm its command asks for over ``hold_s`` (PX4 compares the ESC's current with the throttle,
``FD_ACT_MOT_C2T``; the simulated ESC reports both, the rpm being the cleaner signal).  On
the attitude path, where PX4's allocator chooses the commands, the rotor turning far below the
others (:meth:`EscDetector._alone_rule`).

A moment residual alone is no loss: a lost rotor takes its force and its moment, while a wrong
inertia (``J w'`` mis-modelled on an attitude step) or an outside torque leave a moment only,
which ``A^-1`` also turns into one rotor's deficit; a rotor is judged lost only when the force
residual holds ``force_share`` of the force its deficit would leave missing
(:meth:`ResidualDetector.force_consistency`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.frames import quat_to_rot
from dynamics.vehicle import VehicleModel

Vec = NDArray[Any]


@dataclass(frozen=True)
class Detection:
    """A rotor judged lost: which (0-based), when [s], and the thrust share missing then."""

    rotor: int
    t_s: float
    share: float
    source: str  # "residual" or "esc"


def hover_share_u(vehicle: VehicleModel, g_m_s2: float = 9.80665) -> float:
    """The command [Hz^2] each rotor gives when all share the weight equally (the scale the
    detectors judge "commanded enough to tell" against)."""
    from dynamics.allocation import force_matrix

    return float(vehicle.mass_kg * g_m_s2 / max(float(np.sum(force_matrix(vehicle)[2])), 1e-12))


@dataclass(frozen=True)
class ResidualConfig:
    tau_s: float = 0.02  # low-pass time constant of the momentum derivative
    loss_share: float = 0.6  # a rotor missing this share of its thrust ...
    margin: float = 0.45  # ... more than the median of the others by this much ...
    hold_s: float = 0.03  # ... for this long
    min_share: float = 0.2  # rotors commanded below this share of hover are not judged
    min_height_m: float = 0.15  # nearer the ground its reaction force is in the residual
    # ... and the force residual holds this share of the force the lost thrust would leave
    # missing: a lost rotor takes its force and its moment, a wrong inertia or an outside
    # torque only a moment (which A^-1 also spreads over the rotors)
    force_share: float = 0.5


def median_of_others(x: Vec) -> Vec:
    """Element ``i``: the median of ``x`` without ``x[i]`` (``np.median(np.delete(x, i))``,
    the same numbers, for all ``i`` from one sort)."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    if n < 2:
        raise ValueError(f"the median of the others needs two values or more, got {n}")
    order = np.argsort(x, kind="stable")
    s = x[order]
    rank = np.empty(n, dtype=np.intp)
    rank[order] = np.arange(n)

    def kth(k: int) -> Vec:  # the k-th smallest of the others: s with s[rank[i]] left out
        return np.where(k < rank, s[k], s[min(k + 1, n - 1)])

    m = n - 1
    if m % 2:
        return kth(m // 2)
    return (kth(m // 2 - 1) + kth(m // 2)) / 2.0


class ResidualDetector:
    """Streams state samples and the commands the rotors should be giving; says when one is
    lost (:class:`Detection`, once)."""

    def __init__(
        self,
        vehicle: VehicleModel,
        g_m_s2: float = 9.80665,
        config: ResidualConfig | None = None,
        lag: bool = False,
        u_max: Vec | None = None,
    ) -> None:
        from dynamics.allocation import force_matrix, moment_matrix

        self.cfg = config or ResidualConfig()
        self.F, self.M = force_matrix(vehicle), moment_matrix(vehicle)
        self.A_inv = np.linalg.inv(np.vstack([self.F, self.M]))
        self.m = float(vehicle.mass_kg)
        self.J = np.array(vehicle.inertia_kg_m2, dtype=float)
        self.g_W = np.array([0.0, 0.0, -g_m_s2])
        self.u_hover = hover_share_u(vehicle, g_m_s2)
        self.u_max = None if u_max is None else np.asarray(u_max, dtype=float)
        self.lag = lag
        tau_up = np.array([r.time_constant_up_s for r in vehicle.rotors])
        tau_down = np.array([r.time_constant_down_s for r in vehicle.rotors])
        self._tau = (tau_up, tau_down)
        self.r = np.zeros(6)
        self.share = np.zeros(vehicle.n_rotors)
        self._prev: tuple[float, Vec, Vec] | None = None
        self._speed: Vec | None = None  # the modelled rotor speeds [rev/s]
        self._since: dict[int, float] = {}
        self.detection: Detection | None = None
        # the largest (share - median of the others) seen: how near a fault-free flight came
        self.peak_isolation = 0.0

    def applied(self, u_cmd: Vec, dt_s: float) -> Vec:
        """The command the rotors give after the modelled lag and limits (advances the lag)."""
        u = np.asarray(u_cmd, dtype=float)
        if self.u_max is not None:
            u = np.clip(u, 0.0, self.u_max)
        if not self.lag:
            return u
        w_cmd = np.sign(u) * np.sqrt(np.abs(u))
        if self._speed is None:
            self._speed = w_cmd.copy()
        tau = np.where(w_cmd > self._speed, self._tau[0], self._tau[1])
        self._speed = w_cmd + (self._speed - w_cmd) * np.exp(-dt_s / tau)
        return np.abs(self._speed) * self._speed

    def update(
        self, t_s: float, p_W: Vec, v_W: Vec, q_WB: Vec, w_B: Vec, u_applied: Vec
    ) -> Detection | None:
        """One sample (its time, position, velocity, attitude, rate) and the command the rotors
        were giving since the previous one.  Within ``min_height_m`` of the ground (z = 0)
        nothing is judged: standing, taking off and touching down, the ground pushes too."""
        v_W, w_B = np.asarray(v_W, dtype=float), np.asarray(w_B, dtype=float)
        prev, self._prev = self._prev, (t_s, v_W, w_B)
        if prev is None or t_s <= prev[0]:
            return self.detection
        dt = t_s - prev[0]
        R = quat_to_rot(np.asarray(q_WB, dtype=float))
        w_mid = 0.5 * (w_B + prev[2])
        force = R.T @ (self.m * (v_W - prev[1]) / dt - self.m * self.g_W) - self.F @ u_applied
        Jw = self.J @ w_mid
        gyro = np.array([  # w_mid x J w_mid, as np.cross computes it (a third of the time)
            w_mid[1] * Jw[2] - w_mid[2] * Jw[1],
            w_mid[2] * Jw[0] - w_mid[0] * Jw[2],
            w_mid[0] * Jw[1] - w_mid[1] * Jw[0],
        ])
        moment = self.J @ (w_B - prev[2]) / dt + gyro - self.M @ u_applied
        a = 1.0 - math.exp(-dt / self.cfg.tau_s)
        self.r += a * (np.concatenate([force, moment]) - self.r)
        deficit = -self.A_inv @ self.r
        judged = u_applied > self.cfg.min_share * self.u_hover
        if float(p_W[2]) < self.cfg.min_height_m:
            judged = np.zeros_like(judged)
        self.share = np.where(judged, deficit / np.maximum(u_applied, 1e-9), 0.0)
        if self.detection is not None:
            return self.detection
        isolation = self.share - median_of_others(self.share)
        if judged.any():
            self.peak_isolation = max(self.peak_isolation, float(isolation[judged].max()))
        candidates = judged & (self.share >= self.cfg.loss_share) & (isolation >= self.cfg.margin)
        for i in range(len(self.share)):
            lost = bool(candidates[i]) and (
                self.force_consistency(i, float(deficit[i])) >= self.cfg.force_share
            )
            if not lost:
                self._since.pop(i, None)
                continue
            since = self._since.setdefault(i, t_s)
            if t_s - since >= self.cfg.hold_s - 1e-9:
                self.detection = Detection(i, t_s, float(self.share[i]), "residual")
        return self.detection

    def force_consistency(self, rotor: int, deficit: float) -> float:
        """How much of the force a loss of ``deficit`` on ``rotor`` would leave missing is in
        the force residual: its projection on that force, over that force's length squared
        (1 for a rotor that lost it, near 0 when the residual is a moment only)."""
        expected = -self.F[:, rotor] * deficit
        norm2 = float(expected @ expected)
        if norm2 <= 0.0:
            return 0.0
        return float(self.r[:3] @ expected) / norm2


def detect_in_log(
    vehicle: VehicleModel,
    t_s: Vec,
    p_W: Vec,
    v_W: Vec,
    q_WB: Vec,
    w_B: Vec,
    u_cmd: Vec,
    lag: bool = False,
    saturate: bool = False,
    delay_periods: int = 0,
    config: ResidualConfig | None = None,
) -> ResidualDetector:
    """Run the residual detector over a logged flight (the states the controller saw and its
    commands, ``delay_periods`` of measurement delay between them); returns it, with its
    detection (or None) and its last shares."""
    u_max = np.array([r.max_u_hz2 for r in vehicle.rotors]) if saturate else None
    det = ResidualDetector(vehicle, config=config, lag=lag, u_max=u_max)
    dt = float(t_s[1] - t_s[0]) if len(t_s) > 1 else 1.0
    applied = np.array([det.applied(u, dt) for u in u_cmd])
    for k in range(len(t_s)):
        j = k - delay_periods - 1  # the command that acted over the step that ended at k
        if j < 0:
            det.update(float(t_s[k]), p_W[k], v_W[k], q_WB[k], w_B[k], applied[0])
            continue
        det.update(float(t_s[k]), p_W[k], v_W[k], q_WB[k], w_B[k], applied[j])
    return det


# ESC_STATUS as the stack asks PX4 for it on the attitude path (SET_MESSAGE_INTERVAL), where
# the ESCs are all it has to find a loss by: PX4's Onboard default is 10 Hz
ESC_STATUS_ATTITUDE_HZ = 50.0


def detect_in_flight(
    vehicle: VehicleModel, cfg: Any, res: Any, seed: int = 5, config: ResidualConfig | None = None
) -> ResidualDetector:
    """The residual detector over a flown in-process run (``cfg`` its RunConfig, ``res`` its
    RunResult): on what a motion capture would have seen of it (Table 4.12 noise on the logged
    states, drawn from ``seed``) and the controller's commands, with the run's motor lag,
    saturation and command delay."""
    from dynamics.sensors import MeasurementNoise, NoiseConfig
    from dynamics.state import State

    mn = MeasurementNoise(NoiseConfig(), np.random.default_rng(seed))
    seen = [
        mn.apply(State(res.p_W[k], res.v_W[k], res.q_WB[k], res.w_B[k]))
        for k in range(len(res.t_s))
    ]
    return detect_in_log(
        vehicle, res.t_s, res.p_W, np.array([s.v_W for s in seen]),
        np.array([s.q_WB for s in seen]), np.array([s.w_B for s in seen]), res.u_hz2,
        lag=cfg.motor_lag, saturate=cfg.saturate,
        delay_periods=cfg.delay_periods("command_delay_ms"), config=config,
    )  # fmt: skip


@dataclass(frozen=True)
class EscConfig:
    timeout_s: float = 0.3  # PX4's telemetry timeout (FailureDetector::updateMotorStatus)
    rpm_share: float = 0.5  # a motor below this share of the rpm it is asked for ...
    hold_s: float = 0.05  # ... for this long
    min_share: float = 0.2  # rotors commanded below this share of hover are not judged
    # without the commands (the attitude path): the motor furthest below the median of the
    # others, under this share of it (a healthy HR01 flying NT03 stays above 0.55) ...
    alone_share: float = 0.25
    alone_reports: int = 2  # ... in this many reports in a row (ESC_STATUS: 10 Hz on Onboard)
    alone_min_rpm: float = 1500.0  # ... while the others turn (airborne: hover is ~3900 rpm)


class EscDetector:
    """Motor failure from ESC reports (rpm, online bits) against the commands sent."""

    def __init__(self, n_rotors: int, u_hover: float, config: EscConfig | None = None) -> None:
        self.cfg = config or EscConfig()
        self.n = n_rotors
        self.u_hover = u_hover
        self.last_report = np.full(n_rotors, -math.inf)  # [s] of the last report of each ESC
        self._low_since: dict[int, float] = {}
        self._alone: tuple[int, int] = (-1, 0)  # (rotor, reports in a row) of the rule alone
        self.detection: Detection | None = None

    def report(self, t_s: float, rpm: Vec, online: int, u_cmd: Vec | None) -> Detection | None:
        """ESC reports at ``t_s`` (ESC_STATUS rpm, ESC_INFO online bits) and the command then:
        each rotor's rpm against the rpm its command asks for.  Without the command (``None``:
        PX4's allocator chose it, on the attitude path) a motor is lost when it turns far below
        the median of the others in ``alone_reports`` reports in a row (:meth:`_alone_rule`),
        or its telemetry times out."""
        if u_cmd is None:
            self._alone_rule(t_s, np.asarray(rpm, dtype=float), online)
        for i in range(self.n):
            if online & (1 << i):
                self.last_report[i] = t_s
            if u_cmd is None:
                continue
            u_i = float(u_cmd[i])
            asked = 60.0 * math.sqrt(max(u_i, 0.0))
            low = (
                online & (1 << i)
                and u_i > self.cfg.min_share * self.u_hover
                and float(rpm[i]) < self.cfg.rpm_share * asked
            )
            if not low:
                self._low_since.pop(i, None)
                continue
            since = self._low_since.setdefault(i, t_s)
            if self.detection is None and t_s - since >= self.cfg.hold_s - 1e-9:
                self.detection = Detection(i, t_s, 1.0 - float(rpm[i]) / asked, "esc")
        return self.check(t_s)

    def _alone_rule(self, t_s: float, rpm: Vec, online: int) -> None:
        """The commands unknown: the rotor whose rpm is furthest below the median of the
        others, when under ``alone_share`` of it while they turn.  After a loss on the attitude
        path PX4's allocation drives the rotor opposite the lost one towards zero too (the five
        hover on a force with no moment only near one body direction, `inspect --rotor-loss`),
        but later: in the first report after a loss the stopped one is the lowest."""
        if self.detection is not None or online != (1 << self.n) - 1:
            return
        ratio = np.empty(self.n)
        for i in range(self.n):
            others = float(np.median(np.delete(rpm, i)))
            ratio[i] = rpm[i] / others if others >= self.cfg.alone_min_rpm else np.inf
        i = int(np.argmin(ratio))
        if not ratio[i] < self.cfg.alone_share:
            self._alone = (-1, 0)
            return
        n = self._alone[1] + 1 if self._alone[0] == i else 1
        self._alone = (i, n)
        if n >= self.cfg.alone_reports:
            self.detection = Detection(i, t_s, 1.0 - float(ratio[i]), "esc")

    def check(self, t_s: float) -> Detection | None:
        """The telemetry timeout: an ESC that has reported and then went silent (PX4's rule)."""
        if self.detection is None:
            for i in range(self.n):
                seen = math.isfinite(self.last_report[i])
                if seen and t_s - self.last_report[i] > self.cfg.timeout_s:
                    self.detection = Detection(i, t_s, 1.0, "esc")
                    break
        return self.detection


class LossMonitor:
    """The offboard stack's watch for a lost rotor: the residual detector on each ODOMETRY
    sample against the rotor command sent for the one before (the motors path only: on the
    attitude path PX4's allocator chooses the commands), and the ESC detector on ESC_STATUS and
    ESC_INFO.  ``first`` is the earlier of the two; both are kept."""

    def __init__(self, vehicle: VehicleModel, motors_path: bool, g_m_s2: float = 9.80665) -> None:
        u_max = np.array([r.max_u_hz2 for r in vehicle.rotors], dtype=float)
        # a real vehicle's motors lag and saturate (the simulated vehicle's do too)
        self.residual = (
            ResidualDetector(vehicle, g_m_s2, lag=True, u_max=u_max) if motors_path else None
        )
        n = vehicle.n_rotors
        self.esc = EscDetector(n, hover_share_u(vehicle, g_m_s2))
        self._u_sent: Vec | None = None
        self._t_sent: float | None = None
        self._rpm = np.zeros(n)
        self._online = 0
        self._u_last = np.zeros(n)

    def sample(self, t_s: float, state: Any) -> None:
        """A new sample (vehicle time ``t_s``): judged against the command that acted since the
        previous one."""
        if self.residual is None or self._u_sent is None or self._t_sent is None:
            return
        self.residual.update(t_s, state.p_W, state.v_W, state.q_WB, state.w_B, self._u_sent)

    def sent(self, t_s: float, u: Vec) -> None:
        """The rotor command just sent for the sample of ``t_s`` (it acts until the next)."""
        self._u_last = np.asarray(u, dtype=float)
        if self.residual is not None:
            dt = t_s - self._t_sent if self._t_sent is not None else 0.0
            self._u_sent = self.residual.applied(u, max(dt, 1e-3))
        self._t_sent = t_s

    def esc_message(self, msg: Any) -> None:
        """ESC_STATUS (rpm of four ESCs from ``index``) or ESC_INFO (their online bits)."""
        i0 = int(msg.index)
        n = len(self._rpm)
        if msg.get_type() == "ESC_INFO":
            k = min(4, n - i0)
            mask = ((1 << k) - 1) << i0
            self._online = (self._online & ~mask) | ((int(msg.info) << i0) & mask)
            return
        k = min(4, n - i0)
        if k <= 0:
            return
        self._rpm[i0 : i0 + k] = msg.rpm[:k]
        if i0 + k >= n:  # the last batch: a whole report
            u = self._u_last if self.residual is not None else None  # PX4's own on attitude
            self.esc.report(msg.time_usec * 1e-6, self._rpm, self._online, u)

    @property
    def first(self) -> Detection | None:
        found = [d for d in (self.residual and self.residual.detection, self.esc.detection) if d]
        return min(found, key=lambda d: d.t_s) if found else None
