"""PX4's controller chain on the vehicle (mavlink_bridge.px4.control_chain), alone: which
module drives the rotors in each mode, and the output functions."""

from __future__ import annotations

import numpy as np
import pytest

from dynamics.state import State
from mavlink_bridge.px4.airframe import airframe_values
from mavlink_bridge.px4.commander import Commander
from mavlink_bridge.px4.control_chain import ControlChain, OffboardSetpoint
from mavlink_bridge.px4.inner_loop import hover_thrust, tuned_gains
from mavlink_bridge.px4.mc_pos_control import Setpoint
from mavlink_bridge.px4.modes import FlightMode
from mavlink_bridge.px4.params import vehicle_params


def _chain(hr01, **params):
    af = airframe_values(hr01)
    table = vehicle_params(
        af, rate_hz=100, physics_hz=1000, inner=tuned_gains(af, hr01.inertia_kg_m2),
        hover_thrust=hover_thrust(af, hr01.mass_kg),
    )  # fmt: skip
    for name, value in params.items():
        table.set(name, value)
    return ControlChain(table, af, hr01.max_speed_hz, 1000.0, 100.0), table


def _level(z=1.0):
    return State.at_rest(np.array([0.0, 0.0, z]), np.array([1.0, 0.0, 0.0, 0.0]))


def test_disarmed_nothing_turns(hr01):
    chain, table = _chain(hr01)
    c = Commander(table)
    osp = OffboardSetpoint(hr01.n_rotors, kind="motors", active=True, u=np.ones(6))
    assert chain.held(c, osp, True)
    assert np.all(chain.rotor_command(c, osp, _level(0.0), True) == 0)


def test_offboard_rotor_commands_pass_through_the_outputs_and_a_swap_swaps_them(hr01):
    u = np.arange(1.0, 7.0) * 1000.0
    for funcs, want in (({}, u), ({"PWM_MAIN_FUNC1": 102, "PWM_MAIN_FUNC2": 101}, u[[1, 0, 2, 3, 4, 5]]),
                        ({"PWM_MAIN_FUNC6": 0}, np.r_[u[:5], 0.0])):  # fmt: skip
        chain, table = _chain(hr01, **funcs)
        c = Commander(table)
        c.armed, c.mode = True, FlightMode.OFFBOARD
        osp = OffboardSetpoint(hr01.n_rotors, kind="motors", active=True, u=u)
        assert chain.held(c, osp, False)
        np.testing.assert_array_equal(chain.rotor_command(c, osp, _level(), False), want)
        assert chain.one_kernel(c, osp, False) is False  # held: no inner loop at all


def test_hold_is_flown_by_the_position_controller_into_the_inner_loop(hr01):
    """Armed in Hold at the setpoint, level and at rest: mc_pos_control asks for hover thrust
    along the vertical, and the allocation spreads it over the six rotors."""
    chain, table = _chain(hr01)
    c = Commander(table)
    s = _level()
    c.armed, c.mode, c.flew = True, FlightMode.HOLD, True
    c.setpoint = Setpoint(np.array(s.p_W), 0.0)
    osp = OffboardSetpoint(hr01.n_rotors)
    assert chain.drives_inner(c, osp, False) and not chain.held(c, osp, False)
    chain.update(c, osp, s, False)
    assert chain.inner.sp is not None
    u = chain.rotor_command(c, osp, s, False)
    assert np.all(u > 0)
    # the hover the allocation computes for this vehicle (a different owner of the same
    # physics: dynamics.allocation), to the accuracy of MPC_THR_HOVER's 4 digits
    from dynamics.allocation import Allocation

    hover = Allocation(hr01).hover_u(hr01.mass_kg, 9.81)
    assert np.sum(u) == pytest.approx(np.sum(hover), rel=0.02)


def test_offboard_position_setpoints_need_the_stream_to_be_active(hr01):
    chain, table = _chain(hr01)
    c = Commander(table)
    c.armed, c.mode = True, FlightMode.OFFBOARD
    osp = OffboardSetpoint(hr01.n_rotors, kind="position", position=Setpoint(np.zeros(3), 0.0))
    assert chain.position_setpoint(c, osp, False) is None  # not active: nothing flown
    osp.active = True
    assert chain.position_setpoint(c, osp, False) is osp.position
    osp.stop()
    assert not chain.drives_inner(c, osp, False)


def test_a_gyro_rate_that_does_not_divide_the_physics_rate_is_refused(hr01):
    chain, table = _chain(hr01)
    before = chain.inner
    table.param("IMU_GYRO_RATEMAX").value = 300.0  # 1000 Hz physics: not a divisor
    reason = chain.param_changed("IMU_GYRO_RATEMAX")
    assert reason is not None and "IMU_GYRO_RATEMAX" in reason
    assert chain.inner is before
