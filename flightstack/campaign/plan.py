"""The thesis' validation campaign (chapter 4) as data: which runs stand behind which table.

Every table of SPEC section 12 is a :class:`Group`: a KPI table and/or an RMSE table, and rows
that each name a thesis row and the :class:`~flightstack.runtime.runner.RunConfig` that reproduces it.
The campaign runs every group under every ``reference_derivatives`` policy; noisy rows are
repeated over ``seeds`` seeds.  Identical configurations are run once and shared.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from typing import Any

import tomllib

from flightstack.runtime.runner import RunConfig, physics_nt03
from flightstack.tasks import REFERENCE_POLICIES

QUICK_DURATION_S = {"nt01": 3.0, "nt02": 3.0, "nt03": 8.0}
# the columns of the thesis' KPI and RMSE tables (data/thesis_tables.toml), with their headings
KPI_COLS = ("u_norm_hz", "ep_norm_m", "ea_deg", "msi")
KPI_HEAD = ("‖u‖ [Hz]", "‖e_p‖ [m]", "e_a [°]", "MSI")
RMSE_COLS = ("x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg")
RMSE_HEAD = ("x [m]", "y [m]", "z [m]", "φ [°]", "θ [°]", "ψ [°]")


@dataclass(frozen=True)
class Row:
    """One thesis row: its key in the data file, our label and the run behind it."""

    thesis_key: str
    label: str
    config: RunConfig
    mavlink: bool = False
    # a MAVLink row's ODOMETRY: "truth" (the thesis' Gazebo setting, `vehicle --odometry
    # truth`) or "estimate" (PX4's estimator on the IMU and the forwarded motion capture)
    odometry: str = "truth"

    @property
    def noisy(self) -> bool:
        return self.config.noise


@dataclass(frozen=True)
class Group:
    """Thesis tables that share runs (a KPI table and its RMSE companion)."""

    name: str
    kpi_table: str | None
    rmse_table: str | None
    rows: tuple[Row, ...]
    policies: tuple[str, ...] | None = None  # None: every policy of the campaign


@dataclass(frozen=True)
class CampaignRun:
    """One execution: a configuration under a policy, with a seed."""

    key: str
    config: RunConfig
    mavlink: bool = False
    keep_series: bool = False
    odometry: str = "truth"  # a MAVLink run's ODOMETRY source (Row.odometry)


def _nt01(controller: str = "hc", **kw: Any) -> RunConfig:
    return RunConfig(controller=controller, task="nt01", **kw)


GAZEBO_GROUP = "What explains Table 4.18"


@dataclass(frozen=True)
class Effect:
    """One candidate explanation of the thesis' Gazebo result, as changes to physics NT03."""

    name: str
    label: str
    changes: tuple[tuple[str, Any], ...]
    delay_ms: float = 0.0
    wind_m_s: float = 0.0


GAZEBO_EFFECTS = (
    Effect("none", "none (ideal air, no delay)", ()),
    Effect("aero", "rotor aerodynamics", (("aero", True),)),
    Effect(
        "wind2",
        "aero + wind 2 m/s, light turbulence",
        (("aero", True), ("wind_m_s", (2.0, 0.0, 0.0)), ("turbulence", "light")),
        wind_m_s=2.0,
    ),
    Effect(
        "wind5",
        "aero + wind 5 m/s, moderate turbulence",
        (("aero", True), ("wind_m_s", (5.0, 0.0, 0.0)), ("turbulence", "moderate")),
        wind_m_s=5.0,
    ),
    Effect("delay10", "delay 10 ms", (("delay_ms", 10.0),), delay_ms=10.0),
    Effect("delay20", "delay 20 ms", (("delay_ms", 20.0),), delay_ms=20.0),
    Effect("delay30", "delay 30 ms", (("delay_ms", 30.0),), delay_ms=30.0),
    Effect("delay40", "delay 40 ms", (("delay_ms", 40.0),), delay_ms=40.0),
    Effect("delay50", "delay 50 ms", (("delay_ms", 50.0),), delay_ms=50.0),
    Effect("noise", "sensor noise (Table 4.12)", (("noise", True),)),
    Effect(
        "all",
        "all: aero, wind 2 m/s light, delay 20 ms, noise",
        (
            ("aero", True),
            ("wind_m_s", (2.0, 0.0, 0.0)),
            ("turbulence", "light"),
            ("delay_ms", 20.0),
            ("noise", True),
        ),
        delay_ms=20.0,
        wind_m_s=2.0,
    ),
)


def gazebo_rows() -> tuple[Row, ...]:
    """HC and FC on physics NT03 in process under each effect (thesis key ``effect/HC``)."""
    return tuple(
        Row(
            f"{e.name}/{c.upper()}",
            f"{c.upper()}, {e.label}",
            dataclasses.replace(physics_nt03(c, aero=False), **dict(e.changes)),
        )
        for e in GAZEBO_EFFECTS
        for c in ("hc", "fc")
    )


ACTUATOR_GROUP = "Real actuators: saturation and motor lag"
ACTUATOR_POLICIES = ("exact", "smooth")
ACTUATOR_SETTINGS = (
    ("ideal", False, False),
    ("saturation", True, False),
    ("lag", False, True),
    ("both", True, True),
)
ACTUATOR_CONTROLLERS = ("hc", "hc-revised", "hc-original", "fc", "gc")
# --quick flies a corner of the actuator table: the HC and the GC, ideal rotors and both effects
QUICK_ACTUATOR = (("hc", "gc"), ("ideal", "both"))


def _in_quick(row: Row) -> bool:
    _, controller, setting, _ = row.thesis_key.split("/")
    return controller in QUICK_ACTUATOR[0] and setting in QUICK_ACTUATOR[1]


def actuator_rows() -> tuple[Row, ...]:
    """Every controller on NT01 (numerical gains, 1 kHz) and NT03 (physics gains, 100 Hz, in
    process) under each actuator setting, with protection off and on (key
    ``nt01/hc/both/on``)."""
    rows = []
    for task in ("nt01", "nt03"):
        for c in ACTUATOR_CONTROLLERS:
            base = _nt01(c) if task == "nt01" else physics_nt03(c, aero=False)
            for name, saturate, lag in ACTUATOR_SETTINGS:
                for on in (False, True):
                    cfg = dataclasses.replace(
                        base, saturate=saturate, motor_lag=lag, actuator_protection=on
                    )
                    label = f"{c}, {task}, {name}, protection {'on' if on else 'off'}"
                    rows.append(Row(f"{task}/{c}/{name}/{'on' if on else 'off'}", label, cfg))
    return tuple(rows)


ROTOR_LOSS_GROUP = "Rotor loss"
# when the rotor stops on physics NT03 (60 s): hovering at 2 m rolled -7° (from 5 s), just after
# the attitude step of 33.3 s on the circle, and mid-circle (0.64 m/s)
LOSS_MOMENTS = (("hover", 8.0), ("attitude step", 33.4), ("mid-circle", 40.0))
LOSS_CONTROLLERS = ("hc", "fc", "gc")
# the two setpoint paths, and their keys' suffix: per rotor, and PX4's attitude interface (PX4
# finding the motor and removing it from its allocation, CA_FAILURE_MODE 1)
LOSS_PATHS = (("motors", ""), ("attitude", "/px4"))


def rotor_loss_rows() -> tuple[Row, ...]:
    """Each rotor stopped at each moment of physics NT03 (saturation and motor lag on) under
    each controller on both setpoint paths, the stack detecting and flying on (keys
    ``fc/3/mid-circle``, ``fc/3/mid-circle/px4``)."""
    rows = []
    for path, suffix in LOSS_PATHS:
        for c in LOSS_CONTROLLERS:
            for moment, t_s in LOSS_MOMENTS:
                for rotor in range(1, 7):
                    cfg = dataclasses.replace(
                        physics_nt03(c, aero=False), saturate=True, motor_lag=True,
                        rotor_failures=(f"{rotor}@{t_s:g}",), rotor_loss="fly-on", setpoint=path,
                    )  # fmt: skip
                    label = f"{c.upper()}, rotor {rotor}, {moment}" + (", PX4" if suffix else "")
                    rows.append(Row(f"{c}/{rotor}/{moment}{suffix}", label, cfg))
    return tuple(rows)


def thesis_groups() -> tuple[Group, ...]:
    """The thesis' tables 4.3-4.19 as groups of rows (numerical gains unless noted)."""
    hc = _nt01()
    rows_43 = (
        Row("HC_old", "HC_old (hc-original)", _nt01("hc-original")),
        Row("HC_new", "HC_new (hc)", hc),
    )
    mass = tuple(
        Row(f"HC_+{p}%", f"HC mass +{p} %", _nt01(mass_scale=1 + p / 100)) for p in (10, 15, 20)
    )
    inertia = tuple(
        Row(f"HC_+{p}%", f"HC inertia +{p} %", _nt01(inertia_scale=1 + p / 100))
        for p in (10, 15, 20)
    )
    force = tuple(
        Row(f"HC_{a:g}", f"HC force {a:g} N", _nt01(force_n=a)) for a in (0.1, 0.2, 0.3, 0.4, 0.5)
    )
    torque = tuple(
        Row(f"HC_{b:g}", f"HC torque {b:g} N m", _nt01(torque_nm=b)) for b in (0.5, 0.75, 1.0)
    )
    nominal = Row("HC", "HC", hc)
    test01 = tuple(Row(c.upper(), c.upper(), _nt01(c)) for c in ("hc", "fc", "gc"))
    test02 = tuple(Row(c.upper(), c.upper(), _nt01(c, noise=True)) for c in ("hc", "fc", "gc"))
    test03 = tuple(
        Row(c.upper(), c.upper(), RunConfig(controller=c, task="nt02", noise=True))
        for c in ("hc", "fc")
    )
    physics = (
        tuple(
            Row(
                c.upper(),
                f"{c.upper()} (ground truth)",
                physics_nt03(c),
                mavlink=True,
            )
            for c in ("hc", "fc")
        )
        + (
            # the same flight as the real vehicle flies it: ODOMETRY from PX4's estimator stand-in
            # on the simulated IMU and the motion capture the stack forwards
            Row(
                "HC_EST",
                "HC (PX4's estimate)",
                physics_nt03("hc"),
                mavlink=True,
                odometry="estimate",
            ),
        )
        + tuple(
            # beside the per-motor path, the same flight through PX4's own offboard interface
            # (SET_ATTITUDE_TARGET, the vehicle's emulation of PX4's inner loop): SPEC §13
            Row(
                f"{c.upper()}_PX4",
                f"{c.upper()} via PX4 attitude (ground truth)",
                dataclasses.replace(physics_nt03(c), setpoint="attitude"),
                mavlink=True,
            )
            for c in ("hc", "fc")
        )
    )
    return (
        Group("Original vs improved HC (NT01, ideal)", "4.3", "4.4", rows_43),
        Group("Mass uncertainty", None, "4.5", (nominal, *mass)),
        Group("Inertia uncertainty", None, "4.6", (nominal, *inertia)),
        Group("Constant force", None, "4.7", (nominal, *force)),
        Group("Constant torque", None, "4.8", (nominal, *torque)),
        Group("Test 01: HC, FC, GC on NT01, ideal", "4.10", "4.11", test01),
        Group("Test 02: NT01 with noise", "4.13", "4.14", test02),
        Group("Test 03: NT02 with noise", "4.15", "4.16", test03),
        Group("Physics-based NT03 over MAVLink (lockstep)", "4.18", "4.19", physics),
        Group(GAZEBO_GROUP, None, None, gazebo_rows()),
        Group(ACTUATOR_GROUP, None, None, actuator_rows(), ACTUATOR_POLICIES),
        Group(ROTOR_LOSS_GROUP, None, None, rotor_loss_rows(), ("exact",)),
    )


def configure(
    row: Row, policy: str, seed: int, quick: bool, protection: bool | None = None
) -> RunConfig:
    """The row's configuration under a policy, a seed and the quick durations; ``protection``
    (when not None) sets actuator protection on rows that leave it to the rule."""
    changes: dict[str, Any] = {"reference_derivatives": policy, "seed": seed if row.noisy else 0}
    if protection is not None and row.config.actuator_protection is None:
        changes["actuator_protection"] = protection
    if quick:
        changes["duration_s"] = QUICK_DURATION_S[row.config.task]
    cfg = dataclasses.replace(row.config, **changes)
    if cfg.actuator_protection is not None:
        # protection asked as its rule would set it is the rule's flight: one run, one key
        rule = dataclasses.replace(cfg, actuator_protection=None)
        if rule.protected == cfg.actuator_protection:
            cfg = rule
    return cfg


def run_key(cfg: RunConfig, mavlink: bool, odometry: str = "truth") -> str:
    """A stable identifier of a configuration (the fields that differ from the defaults)."""
    default = RunConfig()
    parts = [
        f"{f.name}={getattr(cfg, f.name)}"
        for f in dataclasses.fields(cfg)
        if getattr(cfg, f.name) != getattr(default, f.name) or f.name in ("controller", "task")
    ]
    head = ("mavlink," if mavlink else "") + ("odometry=estimate," if odometry != "truth" else "")
    return head + ",".join(parts)


def plan(
    quick: bool = False,
    seeds: int = 1,
    policies: tuple[str, ...] = REFERENCE_POLICIES,
    protection: bool | None = None,
) -> tuple[list[CampaignRun], dict[tuple[str, str, str, int], str]]:
    """All unique runs, and the map (table-group name, thesis row, policy, seed) -> run key.

    ``protection``: None leaves actuator protection to each run's rule (on where rotors
    saturate or lag); True/False forces it on every row but the actuator group's."""
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds}")
    runs: dict[str, CampaignRun] = {}
    index: dict[tuple[str, str, str, int], str] = {}
    figure_groups = {"4.3", "4.10", "4.13", "4.15", "4.18"}
    for group in thesis_groups():
        keep = (group.kpi_table or "") in figure_groups
        mine = tuple(p for p in policies if group.policies is None or p in group.policies)
        for row in group.rows:
            if quick and group.name == ACTUATOR_GROUP and not _in_quick(row):
                continue
            if quick and group.name == ROTOR_LOSS_GROUP:
                continue  # the losses happen at 8-40 s; --quick flies 8 s
            for policy in mine:
                for seed in range(1, seeds + 1) if row.noisy else (0,):
                    cfg = configure(row, policy, seed, quick, protection)
                    key = run_key(cfg, row.mavlink, row.odometry)
                    if key not in runs or (keep and not runs[key].keep_series):
                        runs[key] = CampaignRun(
                            key, cfg, row.mavlink, keep_series=keep and policy == "exact",
                            odometry=row.odometry,
                        )  # fmt: skip
                    index[(group.name, row.thesis_key, policy, seed)] = key
    return list(runs.values()), index


def thesis_values() -> dict[str, dict[str, Any]]:
    """The transcribed thesis tables (``flightstack/campaign/data/thesis_tables.toml``)."""
    text = resources.files("flightstack.campaign").joinpath("data/thesis_tables.toml").read_text()
    data = tomllib.loads(text)
    out: dict[str, dict[str, Any]] = {}
    for kind in ("kpi", "rmse"):
        for table, rows in data[kind].items():
            out[table] = {"kind": kind, **rows}
    return out
