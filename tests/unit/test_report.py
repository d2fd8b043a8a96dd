"""Report aggregation: noisy rows over several seeds become mean ± standard deviation."""

from __future__ import annotations

from flightstack.campaign.plan import plan, thesis_groups
from flightstack.campaign.report import write_report


def _kpi(ep: float) -> dict:
    rmse = {k: ep for k in ("x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg")}
    return {
        "u_norm_hz": 105.0,
        "omega_norm_rad_s": 1000.0,
        "ep_norm_m": ep,
        "ea_deg": 0.1,
        "msi": 0.15,
        "rmse": rmse,
    }


def test_seeds_are_aggregated_as_mean_and_std(tmp_path):
    runs, index = plan(quick=True, seeds=2, policies=("exact",))
    test02 = next(g for g in thesis_groups() if g.kpi_table == "4.13").name
    results = {}
    for (group, row, _policy, seed), key in index.items():
        ep = (
            0.002
            if (group == test02 and row == "GC" and seed == 1)
            else 0.004
            if group == test02 and row == "GC"
            else 0.001
        )
        results[key] = {"key": key, "kpi": _kpi(ep), "error": None, "series": None, "wall_s": 0.1}
    report = write_report(
        tmp_path, results, runs, index, quick=True, seeds=2, policies=("exact",)
    ).read_text()
    gc_line = next(
        line
        for line in report.splitlines()
        if line.startswith("| GC | ours, exact") and "±" in line
    )
    assert "0.003 ± 0.0014" in gc_line  # mean of 0.002 and 0.004, sample std 0.00141
    assert sum(1 for (g, r, p, s) in index if g == test02 and r == "GC") == 2


def test_the_gazebo_section_judges_each_effect(tmp_path):
    from flightstack.campaign.gazebo import section, verdicts
    from flightstack.campaign.plan import GAZEBO_EFFECTS

    # FC better everywhere but under "delay50", where HC wins attitude and FC keeps position
    def mean(row, policy, col):
        effect, ctrl = row.split("/")
        if col == "ea_deg":
            return (
                (0.4 if ctrl == "HC" else 2.0)
                if effect == "delay50"
                else (0.5 if ctrl == "HC" else 0.1)
            )
        return 0.02 if ctrl == "HC" else 0.01

    by_name = {e.name: e for e in GAZEBO_EFFECTS}
    assert verdicts(mean, by_name["delay50"], "exact") == (True, True)
    assert verdicts(mean, by_name["aero"], "exact") == (False, True)
    lines = section([mean], ("exact",), tmp_path)
    text = "\n".join(lines)
    assert "Both thesis claims hold under: delay 50 ms (exact)." in text
    assert "HC beats FC on attitude from a delay of 50 ms on" in text
    assert (tmp_path / "fig_gazebo_effects.png").is_file()
    nan = section([lambda *_: float("nan")], ("exact",), tmp_path)
    assert "Under no effect" in "\n".join(nan)
