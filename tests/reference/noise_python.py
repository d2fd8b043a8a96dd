"""The measurement noise in dynamics.frames' Python: the reference the noise kernel
(dynamics.kernels.noisy_state, which MeasurementNoise.apply calls) is held to, bit for bit."""

from __future__ import annotations

from dynamics.frames import euler_zyx_from_quat, quat_from_euler_zyx
from dynamics.sensors import MeasurementNoise
from dynamics.state import State


def apply_python(noise: MeasurementNoise, state: State) -> State:
    """:meth:`MeasurementNoise.apply` with the same draw, through the scalar frame functions."""
    n = noise.rng.standard_normal(12) * noise.std
    rpy = euler_zyx_from_quat(state.q_WB) + n[3:6]
    return State(
        state.p_W + n[0:3],
        state.v_W + n[6:9],
        quat_from_euler_zyx(rpy),
        state.w_B + n[9:12],
    )
