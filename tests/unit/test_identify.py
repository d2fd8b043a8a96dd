"""The setup search's pieces: the declared unknowns, setups to run options, the objective, and
the two run options it added (a filtered numeric derivative, shifted steps)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.campaign import identify as ident
from flightstack.campaign.identify import (
    BY_NAME,
    CAP_DECADES,
    UNKNOWNS,
    Cell,
    IdentifyError,
    cell_residual,
    check_setup,
    full_setup,
    parse_tables,
    score,
    setup_changes,
)
from flightstack.runtime.runner import RunConfig, RunError, run_closed_loop
from flightstack.tasks import ReferenceSampler, TaskError, make_task, shift_steps

# --- the declared space ---------------------------------------------------------------------


def test_every_unknown_says_why_it_is_open_and_its_default_is_in_range():
    for u in UNKNOWNS:
        assert len(u.thesis) > 30, u.name
        u.check(u.default)
        if u.when is not None:  # a conditional unknown depends on one declared before it
            names = [x.name for x in UNKNOWNS]
            assert names.index(u.when[0]) < names.index(u.name)
            for v in u.when[1]:
                BY_NAME[u.when[0]].check(v)


def test_a_full_setup_holds_exactly_the_unknowns_that_exist_under_it():
    assert "smooth_wn_rad_s" not in full_setup({})
    smooth = full_setup({"reference_derivatives": "smooth"})
    assert smooth["smooth_wn_rad_s"] == 10.0 and "derivative_filter" not in smooth
    numeric = full_setup({"reference_derivatives": "numeric", "derivative_filter": "low-pass"})
    assert numeric["derivative_filter_hz"] == 20.0
    # a child whose parent is not there is dropped
    assert "derivative_filter_hz" not in full_setup({"derivative_filter_hz": 50.0})


def test_bad_setups_are_refused_with_what_is_wrong():
    with pytest.raises(IdentifyError, match="unknown setup entries.*solver_step"):
        check_setup({"solver_step": 1e-3})
    with pytest.raises(IdentifyError, match="delay_periods = 11 is outside its range"):
        check_setup({"delay_periods": 11})
    with pytest.raises(IdentifyError, match="control_hz = 300.0 is outside"):
        check_setup({"control_hz": 300.0})
    # 10 kHz control with two solver steps per period: a 5e-5 s step, below the range
    with pytest.raises(IdentifyError, match="solver step of 5e-05 s"):
        check_setup({"control_hz": 10000.0, "solver_substeps": 2})


def test_a_setup_becomes_the_run_options_it_names():
    c = setup_changes(
        {
            "solver": "ode1", "control_hz": 500.0, "solver_substeps": 5,
            "reference_derivatives": "numeric", "derivative_filter": "low-pass",
            "derivative_filter_hz": 40.0, "delay_periods": 3, "saturate": True,
            "step_shift_s": -0.25, "w_d_dot": "zero", "fc_schedule": True, "from_s": 5.0,
        }
    )  # fmt: skip
    assert c["integrator"] == "semi_implicit"
    assert (c["control_hz"], c["physics_hz"]) == (500.0, 2500.0)
    assert c["delay_ms"] == pytest.approx(6.0)  # three 2 ms periods
    assert c["derivative_filter_hz"] == 40.0 and "smooth_wn_rad_s" not in c
    assert c["actuator_protection"] is False  # the thesis' laws, unprotected, on real rotors
    assert (c["step_shift_s"], c["w_d_dot"], c["fc_schedule"], c["from_s"]) == (
        -0.25, "zero", True, 5.0,
    )  # fmt: skip
    cfg = RunConfig(**c)  # every combination the space allows is a valid run
    assert cfg.delay_periods() == 3
    ideal = setup_changes({})
    assert ideal["actuator_protection"] is None and ideal["integrator"] == "rk4"


def test_the_quick_space_is_enumerated_without_repeats():
    setups = list(ident._enumerate(ident._space(quick=True)))
    assert len(setups) == 18 == ident.space_size(ident._space(quick=True))
    keys = {tuple(sorted(full_setup(s).items())) for s in setups}
    assert len(keys) == 18
    assert math.isinf(ident.space_size(ident._space(quick=False)))


def test_only_in_process_numerical_tables_can_be_fitted():
    assert parse_tables("4.3, 4.11") == ("4.3", "4.11")
    with pytest.raises(IdentifyError, match=r"\['4.18'\] cannot be identified"):
        parse_tables("4.3,4.18")
    with pytest.raises(IdentifyError, match="empty list"):
        parse_tables(" , ")


# --- the objective ----------------------------------------------------------------------------


def test_a_cell_scores_its_distance_in_decades_to_the_printed_interval():
    # 0.0405 printed with 4 decimals is [0.04045, 0.04055]
    assert cell_residual(0.0405, 0.0405, 4) == 0.0
    assert cell_residual(0.04054, 0.0405, 4) == 0.0
    assert cell_residual(0.4055, 0.0405, 4) == pytest.approx(1.0)
    assert cell_residual(0.004045, 0.0405, 4) == pytest.approx(1.0)
    # a printed 0.0000 is [0, 0.00005]: anything below is a match
    assert cell_residual(1e-9, 0.0, 4) == 0.0
    assert cell_residual(5e-3, 0.0, 4) == pytest.approx(2.0)
    assert cell_residual(math.nan, 0.1, 4) == CAP_DECADES  # a failed flight
    assert cell_residual(1e9, 0.1, 4) == CAP_DECADES


def test_every_table_weighs_the_same_whatever_its_cell_count():
    def c(table: str, r: float) -> Cell:
        return Cell(table, "HC", "x_m", 1.0, 1.0, r)

    # one table of four cells at 1 decade, one of a single cell at 0: sqrt((1 + 0) / 2)
    cells = [c("4.3", 1.0)] * 4 + [c("4.4", 0.0)]
    assert score(cells) == pytest.approx(math.sqrt(0.5))
    assert score([c("4.3", 0.5)] * 3) == pytest.approx(0.5)


# --- the run options the search needs ----------------------------------------------------------


def test_a_filtered_numeric_derivative_keeps_the_step_and_spreads_its_impulse():
    task = make_task("nt01", 20.0)
    dt = 1e-3
    t = np.arange(20000) * dt
    raw = ReferenceSampler(task, "numeric", dt).sample(t)
    filt = ReferenceSampler(task, "numeric", dt, derivative_filter_hz=10.0).sample(t)
    k = 12000  # the 45 deg yaw step at 12 s
    assert np.array_equal(raw["q"], filt["q"])  # q_r keeps its steps
    # the raw difference puts the whole step into one sample (a 45 deg turn about the world
    # vertical, seen from the rolled body); the filter spreads it
    peak = np.linalg.norm(raw["w"][k])
    assert peak == pytest.approx(math.radians(45) / dt, rel=1e-6)
    assert np.linalg.norm(filt["w"][k]) < 0.1 * peak
    # the low-pass has unit DC gain: the rate still integrates to the 45 deg turn
    window = slice(11000, 19000)
    turn = np.linalg.norm(np.sum(filt["w"][window], axis=0) * dt)
    assert turn == pytest.approx(math.radians(45), rel=1e-3)
    # its time constant is 1 / (2 pi f): after one, the rate has decayed to 1/e of its peak
    tau_samples = int(round(1.0 / (2 * math.pi * 10.0) / dt))
    ratio = np.linalg.norm(filt["w"][k + tau_samples]) / np.linalg.norm(filt["w"][k])
    assert ratio == pytest.approx(math.exp(-1.0), rel=0.02)
    # a corner far above the sample rate leaves the differences raw
    wide = ReferenceSampler(task, "numeric", dt, derivative_filter_hz=1e7).sample(t)
    np.testing.assert_allclose(wide["w"], raw["w"], rtol=0, atol=1e-9)


def test_a_filtered_derivative_is_the_same_one_row_or_the_whole_grid():
    task = make_task("nt01", 14.0)
    s = ReferenceSampler(task, "numeric", 1e-3, derivative_filter_hz=25.0)
    grid = s.sample(np.arange(12050) * 1e-3)
    one = s.at(12.049)
    np.testing.assert_array_equal(one.w_B, grid["w"][-1])
    with pytest.raises(TaskError, match="control grid"):
        s.sample(np.array([0.5, 0.7]))


def test_shifted_steps_are_the_same_reference_later():
    task = make_task("nt01")
    later = shift_steps(task, 0.4)
    t = np.arange(0.5, 59.0, 0.01)
    a = ReferenceSampler(later, "exact").sample(t + 0.4)
    b = ReferenceSampler(task, "exact").sample(t)
    np.testing.assert_allclose(a["q"], b["q"], atol=1e-15)  # NT01's attitude is steps only
    with pytest.raises(TaskError, match="first step to or before t = 0"):
        shift_steps(task, -12.0)


def test_the_new_run_options_are_checked_where_the_run_is_configured():
    with pytest.raises(RunError, match="use reference_derivatives numeric"):
        RunConfig(derivative_filter_hz=10.0)
    with pytest.raises(RunError, match="derivative_filter_hz must be >= 0"):
        RunConfig(reference_derivatives="numeric", derivative_filter_hz=-1.0)
    with pytest.raises(RunError, match="step_shift_s must be finite"):
        RunConfig(step_shift_s=math.inf)
    with pytest.raises(RunError, match="first step"):
        run_closed_loop(RunConfig(step_shift_s=-13.0, duration_s=1.0))


def test_a_store_key_ignores_the_new_options_at_their_defaults():
    from flightstack.campaign.store import canonical_config

    data = canonical_config(RunConfig())
    assert "derivative_filter_hz" not in data and "step_shift_s" not in data
    assert canonical_config(RunConfig(step_shift_s=0.5))["step_shift_s"] == 0.5


def test_the_command_line_defaults_are_the_search_defaults():
    from flightstack.cli import build_parser

    args = build_parser().parse_args(["experiments", "identify"])
    assert parse_tables(args.tables) == ident.DEFAULT_TABLES
    assert args.budget is None and args.sampler == "auto" and args.seed == 0
