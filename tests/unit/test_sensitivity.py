"""The campaign's last-bits probe (flightstack/campaign/sensitivity.py) and how the report
marks what moves."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flightstack.campaign import sensitivity as sens
from flightstack.campaign.plan import CampaignRun, run_key
from flightstack.runtime.runner import NUDGE_M, RunConfig, RunError, nudged_state, run_closed_loop
from flightstack.tasks import make_task


def _result(ep: float, error: str | None = None) -> dict:
    kpi = {"u_norm_hz": 100.0, "ep_norm_m": ep, "ea_deg": 0.1, "msi": 1.0}
    return {"kpi": kpi, "error": error}


def test_a_nudge_moves_the_position_by_a_few_ulps_horizontally():
    s = make_task("nt01").initial_state
    assert nudged_state(s, 0) is s
    moved = [nudged_state(s, k).p_W - s.p_W for k in range(1, 6)]
    for d in moved:
        assert np.linalg.norm(d) == pytest.approx(NUDGE_M, rel=1e-6) and d[2] == 0.0
    assert len({tuple(d) for d in moved}) == 5  # each member its own direction
    with pytest.raises(RunError, match="nudge"):
        RunConfig(nudge=-1)
    with pytest.raises(RunError, match="nudge"):
        RunConfig(nudge=True)  # type: ignore[arg-type]


def test_a_story_differs_by_outcome_divergence_time_or_kpi():
    assert not sens.differs(_result(0.01), _result(0.01 * (1 + 1e-5)))
    assert sens.differs(_result(0.01), _result(0.01 * (1 + 1e-3)))
    assert sens.differs(_result(0.01), _result(0.01, "diverged: |p| > 10 m at t = 4.20 s"))
    a = _result(1.0, "diverged: |p| > 10 m at t = 4.20 s")
    assert not sens.differs(a, _result(1.0, "diverged: |p| > 10 m at t = 4.23 s"))
    assert sens.differs(a, _result(1.0, "diverged: |p| > 10 m at t = 4.90 s"))
    assert sens.diverged_at({"error": "RunError: bad"}) == math.inf


def test_only_in_process_runs_with_real_rotors_or_delay_are_probed():
    def run(mavlink: bool = False, **kw):
        cfg = RunConfig(**kw)
        return CampaignRun(run_key(cfg, mavlink), cfg, mavlink)

    assert not sens.probed(run())
    assert sens.probed(run(saturate=True)) and sens.probed(run(motor_lag=True))
    assert sens.probed(run(control_hz=100.0, delay_ms=20.0))
    assert not sens.probed(run(True, saturate=True))
    twin = sens.nudged(run(saturate=True), 1)
    assert twin.config.nudge == 1 and twin.key.endswith("nudge=1") and not twin.keep_series
    members = sens.more_members([run(saturate=True)])
    assert [m.config.nudge for m in members] == list(range(2, sens.ENSEMBLE))


def test_the_spread_holds_whole_ensembles_and_swaps_them_into_the_variants():
    cfg = RunConfig(saturate=True)
    run = CampaignRun(run_key(cfg, False), cfg)
    calm_cfg = RunConfig(motor_lag=True)
    calm = CampaignRun(run_key(calm_cfg, False), calm_cfg)
    results = {run.key: _result(0.01), calm.key: _result(0.02)}
    flown = {sens.nudged(run, k).key: _result(0.01 + k) for k in range(1, sens.ENSEMBLE)}
    flown[sens.nudged(calm, 1).key] = _result(0.02)
    s = sens.spread([run, calm], results, flown)
    assert s.probed == 2 and s.sensitive == {run.key}
    variants = s.variants(results)
    assert len(variants) == sens.ENSEMBLE and variants[0] is results
    assert [v[run.key]["kpi"]["ep_norm_m"] for v in variants] == [0.01 + k for k in range(6)]
    assert all(v[calm.key] is results[calm.key] for v in variants)
    # an ensemble with a member missing (an interrupted campaign) is not reported
    del flown[sens.nudged(run, 3).key]
    assert sens.spread([run, calm], results, flown).members == {}
    text = "\n".join(s.sensitive and sens.spread_section(s, results) or [])
    assert "0.01 – 5.01" in text and "1 of them" in text


def test_an_ideal_flight_keeps_its_story_and_the_lagging_gc_does_not():
    """The probe's premise, on real flights: an ideal HC's nudged twin ends within round-off
    of it, while the unprotected GC behind lagging rotors (its attitude loop unstable behind
    the lag, docs/actuators.md) grows a nudge of 1e-15 m into another outcome: one of the two
    flights diverges within 12 s."""
    calm = RunConfig(task="nt01", duration_s=5.0)
    wild = RunConfig(
        controller="gc", task="nt01", duration_s=12.0, motor_lag=True, actuator_protection=False
    )

    def story(cfg: RunConfig) -> dict:
        r = run_closed_loop(cfg)
        return {"kpi": r.kpi.as_dict(), "error": f"diverged: {r.diverged}" if r.diverged else None}

    assert not sens.differs(story(calm), story(dataclasses.replace(calm, nudge=1)))
    assert sens.differs(story(wild), story(dataclasses.replace(wild, nudge=1)))


def _kpi(ep: float) -> dict:
    rmse = {k: ep for k in ("x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg")}
    return {"u_norm_hz": 105.0, "omega_norm_rad_s": 1e3, "ep_norm_m": ep, "ea_deg": 0.1,
            "msi": 0.15, "rmse": rmse}  # fmt: skip


def test_the_report_marks_what_moves_and_decides_nothing_on_it(tmp_path):
    """A gazebo run whose nudged flights put the FC on either side of the HC, and an
    actuator run that diverges in some of its flights: their rows carry †, the verdict they
    decide is *sensitive*, the divergence is counted apart, and the section lists both."""
    from flightstack.campaign.plan import ACTUATOR_GROUP, GAZEBO_GROUP, plan
    from flightstack.campaign.report import write_report

    runs, index = plan(quick=True, policies=("exact",))
    results = {
        k: {"key": k, "kpi": _kpi(0.001), "error": None, "series": None, "wall_s": 0.1}
        for k in index.values()
    }
    fc = index[(GAZEBO_GROUP, "delay50/FC", "exact", 0)]
    gc = index[(ACTUATOR_GROUP, "nt01/gc/both/off", "exact", 0)]
    lost = "diverged: position error 10.2 m exceeds the divergence bound 10.0 m at t = 4.000 s"
    spread = sens.Spread(
        probed=2,
        members={
            fc: [{**results[fc], "kpi": _kpi(ep)} for ep in (5e-4, 2e-3, 5e-4, 5e-4, 2e-3, 5e-4)],
            gc: [{**results[gc], "error": lost if k % 2 else None} for k in range(sens.ENSEMBLE)],
        },
    )
    results[fc] = spread.members[fc][0]
    text = write_report(
        tmp_path, results, runs, index, quick=True, seeds=1, policies=("exact",), spread=spread
    ).read_text()
    delay50 = next(line for line in text.splitlines() if line.startswith("| delay 50 ms †"))
    assert delay50.endswith("| no | sensitive † |")
    assert "| delay 40 ms | exact |" in text  # a steady row keeps its verdicts, unmarked
    assert "Sensitive (both claims hold in some" not in text  # the attitude claim never held
    assert "(and 1 † whose last bits decide whether they do)" in text
    section = text.split("## Sensitivity to the last bits")[1]
    assert f"`{fc}` | 0 | 0.0005 – 0.002 |" in section and f"`{gc}` | 3 (at 4 s) |" in section


def test_a_claim_that_flips_within_the_spread_is_sensitive():
    from flightstack.campaign.report import Claim, Lookup, _verdicts

    index = {("g", "row", "exact", 0): "k"}
    looks = [Lookup({"k": {"kpi": {"ep_norm_m": ep}}}, index, {"k"}) for ep in (1.0, 3.0, 1.0)]

    def small(look: Lookup, p: str) -> tuple[bool, str]:
        ep = look.mean("g", "row", p, "ep_norm_m")
        return ep < 2.0, f"‖e_p‖ {ep:g}"

    claim = Claim("g", "It is small.", small)
    assert _verdicts(looks[:1], claim, ("exact",))[1] == "  - `exact`: **reproduced**: ‖e_p‖ 1"
    line = _verdicts(looks, claim, ("exact",))[1]
    assert line.startswith("  - `exact`: **sensitive**: reproduced in 2 of 3 flights")
    assert _verdicts([looks[0], looks[2]], claim, ("exact",))[1].endswith("**reproduced**: ‖e_p‖ 1")


def test_the_verdicts_of_a_report_are_read_back_and_compared(tmp_path):
    """verdicts.py reads what a reader takes away from a report (claims per policy, the
    gazebo table's yes/no, each actuator flight's outcome and the checks) and no number;
    a report agrees with itself, and one changed verdict is found and named."""
    from flightstack.campaign.plan import plan
    from flightstack.campaign.report import write_report
    from flightstack.campaign.verdicts import compare, read

    runs, index = plan(quick=True, policies=("exact",))
    results = {
        k: {"key": k, "kpi": _kpi(0.001), "error": None, "series": None, "wall_s": 0.1}
        for k in index.values()
    }
    text = write_report(tmp_path, results, runs, index, quick=True, seeds=1, policies=("exact",))
    text = text.read_text()
    v = read(text)
    sections = {k.split(" | ")[0] for k in v}
    assert {"What explains Table 4.18", "Real actuators: saturation and motor lag"} <= sections
    assert v["Real actuators: saturation and motor lag | NT01 gc both | exact"] == "off ok, on ok"
    assert v["What explains Table 4.18 | delay 50 ms | exact"] == "attitude no, position no"
    claims = [k for k in v if k.endswith("| exact") and "(Table" in k and "4.18 |" not in k]
    assert len(claims) >= 10 and all(
        v[k] in ("reproduced", "not reproduced", "undecided") for k in claims
    )
    assert compare(text, text) == (len(v), [])
    renumbered = text.replace("0.001", "0.002")  # other numbers, the same conclusions
    assert compare(text, renumbered)[1] == []
    flipped = text.replace(
        next(ln for ln in text.splitlines() if ln.startswith("| delay 50 ms | exact")),
        "| delay 50 ms | exact | 1 | 1 | 1 | 1 | yes | no |",
    )
    same, diff = compare(text, flipped)
    assert same == len(v) - 1 and len(diff) == 1 and "delay 50 ms | exact" in diff[0]
