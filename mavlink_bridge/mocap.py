"""The simulated motion-capture system: the true pose, with the thesis' noise, on its own channel.

A lab's motion-capture system (OptiTrack, Vicon) sends its rigid bodies to the companion
computer over the lab's network, not through the autopilot; the companion forwards the pose to
PX4 as external vision (:func:`mavlink_bridge.codec.encode_vision`).  This one runs inside the
vehicle process, which owns the true state, and sends on an endpoint of its own:

* a sample every 1 / ``rate_hz`` of vehicle time (100 Hz by default, a common rate of lab
  systems), taken on the vehicle's control ticks;
* the true state with the thesis' Table 4.12 noise (:class:`dynamics.sensors.NoiseConfig`, the
  thesis' own motion-capture figures for position, attitude, velocity and rate);
* released ``latency_ms`` of vehicle time after it was taken (10 ms by default: capture,
  processing and the network), stamped with the time it was taken;
* as MAVLink ODOMETRY in LOCAL_NED with child frame LOCAL_NED, estimator type MOCAP, from
  system :data:`MOCAP_SYSTEM` (a wire format this project chose; a real lab needs a bridge from
  its system's own protocol, such as NatNet or VRPN, to it).

Pure apart from the endpoint the vehicle gives it: :meth:`MotionCapture.capture` and
:meth:`MotionCapture.released` work in vehicle time and return messages.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from dynamics.sensors import MeasurementNoise, NoiseConfig
from dynamics.state import State
from mavlink_bridge import codec

MOCAP_SYSTEM = 250  # the motion-capture system's MAVLink system id (none of PX4's or ours)
MOCAP_COMPONENT = mavlink2.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY


@dataclass(frozen=True)
class MocapConfig:
    """Rate, latency and noise of the simulated motion-capture system."""

    rate_hz: float = 100.0
    latency_ms: float = 10.0
    noise: NoiseConfig = field(default_factory=NoiseConfig)

    def __post_init__(self) -> None:
        if not (1.0 <= self.rate_hz <= 1000.0):
            raise ValueError(f"motion-capture rate must be in [1, 1000] Hz, got {self.rate_hz!r}")
        if not (0.0 <= self.latency_ms <= 500.0):
            raise ValueError(
                f"motion-capture latency must be in [0, 500] ms, got {self.latency_ms!r}"
            )


class MotionCapture:
    """Samples of the true state at the system's rate, released after its latency."""

    def __init__(self, config: MocapConfig, rng: np.random.Generator) -> None:
        self.cfg = config
        self.noise = MeasurementNoise(config.noise, rng)
        self._k = -1  # the last sample period taken
        self._line: deque[tuple[float, Any]] = deque()
        self.taken = 0
        self.paused = False  # True: the system sees nothing (markers occluded, cable pulled)

    def capture(self, t_s: float, state: State) -> None:
        """A control tick at vehicle time ``t_s``: take a sample if one is due."""
        k = math.floor(t_s * self.cfg.rate_hz + 1e-6)
        if k <= self._k:
            return
        self._k = k
        if self.paused:
            return
        msg = codec.encode_odometry(
            self.noise.apply(state),
            int(round(t_s * 1e6)),
            velocity_frame="local_ned",
            estimator_type=mavlink2.MAV_ESTIMATOR_TYPE_MOCAP,
        )
        self._line.append((t_s + self.cfg.latency_ms * 1e-3, msg))
        self.taken += 1

    def restart(self, t_s: float, rng: np.random.Generator) -> None:
        """Start the sampling again at ``t_s`` with a fresh noise stream; what is on its way is
        dropped (the lockstep vehicle's start of a flight)."""
        self.noise = MeasurementNoise(self.cfg.noise, rng)
        self._line.clear()
        self._k = math.floor(t_s * self.cfg.rate_hz + 1e-6) - 1

    def released(self, t_s: float) -> list[Any]:
        """The samples whose latency has passed at vehicle time ``t_s``, oldest first."""
        out = []
        while self._line and self._line[0][0] <= t_s + 1e-9:
            out.append(self._line.popleft()[1])
        return out
