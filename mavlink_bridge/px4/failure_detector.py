"""PX4 v1.14's motor-failure detector and what its control allocator does with a failure
(pure: the vehicle, and the in-process PX4 path, feed it ESC reports and apply its answer).

**The detector** (``FailureDetector::updateMotorStatus``,
``src/modules/commander/failure_detector/FailureDetector.cpp``, run while FD_ACT_EN is 1):
while armed, for each ESC,

* once it has reported a current above zero it is *valid*; a valid ESC whose telemetry is older
  than 300 ms is *timed out* (the flag clears when reports come again);
* when its throttle (the allocator's output for that motor) is above FD_ACT_MOT_THR and its
  current below throttle x FD_ACT_MOT_C2T for longer than FD_ACT_MOT_TOUT [ms], it is
  *under current*, a flag that is not cleared while armed;

the motor-failure mask is the union of both.  Disarmed, the under-current state is reset.

**The allocator** (``ControlAllocator::check_for_motor_failures`` with CA_FAILURE_MODE 1,
REMOVE_FIRST_FAILING_MOTOR): when the mask changes and it names exactly one motor, and no
motor was removed before, that motor is removed: its column of the effectiveness is zeroed
(``update_effectiveness_matrix_if_needed``), the pseudo-inverse recomputed *with the
normalisation kept* (``ControlAllocationPseudoInverse::updatePseudoInverse`` skips the scale
update after an actuator failure), and the motor's output stopped.  A mask that empties
restores every motor.  CA_FAILURE_MODE 0 (PX4's default) ignores failures.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

ESC_TIMEOUT_S = 0.3  # updateMotorStatus: telemetry older than this has timed out


@dataclass(frozen=True)
class DetectorParams:
    """The FD_ACT_* parameters (PX4 v1.14's defaults, ``failure_detector_params.c``)."""

    enabled: bool = True  # FD_ACT_EN
    throttle_threshold: float = 0.2  # FD_ACT_MOT_THR [norm]
    current_per_throttle_a: float = 2.0  # FD_ACT_MOT_C2T [A per unit throttle]
    time_threshold_s: float = 0.1  # FD_ACT_MOT_TOUT [ms] / 1000


@dataclass
class MotorFailureDetector:
    """The masks of ``FailureDetector::updateMotorStatus`` (bit i: motor i + 1)."""

    n_motors: int
    params: DetectorParams = field(default_factory=DetectorParams)
    valid: int = 0
    timed_out: int = 0
    under_current: int = 0
    last_report_s: np.ndarray = field(init=False)
    has_current: np.ndarray = field(init=False)
    low_since_s: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.last_report_s = np.full(self.n_motors, -np.inf)
        self.has_current = np.zeros(self.n_motors, dtype=bool)
        self.low_since_s = np.full(self.n_motors, np.nan)

    @property
    def mask(self) -> int:
        """The motors failed now (``failure_detector_status.motor_failure_mask``)."""
        return self.timed_out | self.under_current

    def update(
        self, t_s: float, armed: bool, online: int, current_a: np.ndarray, throttle: np.ndarray
    ) -> int:
        """One look at the ESCs at ``t_s``: ``online`` bit i when ESC i reported now, its
        current, and the throttle the allocator gives each motor; returns the mask."""
        if not self.params.enabled:
            return self.mask
        for i in range(self.n_motors):
            if online & (1 << i):
                self.last_report_s[i] = t_s
        if not armed:
            self.low_since_s[:] = np.nan
            self.under_current = 0
            return self.mask
        p = self.params
        for i in range(self.n_motors):
            bit = 1 << i
            reported = bool(online & bit)
            amps = float(current_a[i]) if reported else 0.0
            if not self.valid & bit and amps > 0.0:
                self.valid |= bit
            timed_out = t_s - self.last_report_s[i] > ESC_TIMEOUT_S
            if self.valid & bit and timed_out:
                self.timed_out |= bit
            elif not timed_out:
                self.timed_out &= ~bit
            if amps > np.finfo(np.float32).eps:
                self.has_current[i] = True
            if not self.has_current[i] or not reported:
                continue  # a report that did not come tells nothing of the current
            x = abs(float(throttle[i])) if np.isfinite(throttle[i]) else 0.0
            low = x > p.throttle_threshold and amps < x * p.current_per_throttle_a
            if low and not timed_out:
                if np.isnan(self.low_since_s[i]):
                    self.low_since_s[i] = t_s
            else:
                self.low_since_s[i] = np.nan
            since = self.low_since_s[i]
            if not np.isnan(since) and t_s - since > p.time_threshold_s:
                self.under_current |= bit  # not cleared while armed: the motor is stopped
        return self.mask


def removal(mode: int, handled: int, mask: int) -> int | None:
    """``check_for_motor_failures``: the new handled mask when it changes, else None.

    Mode 1 removes the first failing motor only (exactly one in ``mask``, none handled
    yet); an empty mask restores all (0); mode 0 ignores failures."""
    if mode < 1:
        return None
    if mask == 0:
        return 0 if handled else None
    if mask != handled and handled == 0 and bin(mask).count("1") == 1:
        return mask
    return None


def handle_failures(
    detector: MotorFailureDetector,
    alloc: object,
    mode: int,
    t_s: float,
    armed: bool,
    online: int,
    current_a: np.ndarray,
    throttle: np.ndarray,
) -> int | None:
    """One period of both: the detector on the ESC reports, then CA_FAILURE_MODE's answer
    applied to ``alloc`` (an inner loop's ControlAllocator); the new removed mask, or None."""
    mask = detector.update(t_s, armed, online, current_a, throttle)
    new = removal(mode, alloc.failed, mask)  # type: ignore[attr-defined]
    if new is not None:
        alloc.remove_motors(new)  # type: ignore[attr-defined]
    return new
