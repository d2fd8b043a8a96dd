"""Effort matching: scale a controller's gains until its control effort equals a reference's.

The thesis tunes FC and GC "to achieve the same control input norm as the HC".  Here one
scalar multiplies every gain group of the tuned controller (GC: K_p1..3 and K_R1..3; FC: the
state weights Q, so K scales like its square root), and ``scipy.optimize.brentq`` finds the
scale at which ``u_norm_hz`` matches the reference's within the tolerance (see
:func:`match_effort` for the search and why the default reference policy is ``smooth``).  One scalar keeps the
problem well posed: a single effort figure cannot fix several independent scales.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import scipy.optimize

from flightstack.control.gains import GainSet, load_gains
from flightstack.runtime.runner import RunConfig, run_closed_loop


@dataclass(frozen=True)
class TuneResult:
    scale: float
    u_norm_hz: float
    reference_u_norm_hz: float
    evaluations: int
    gains: GainSet

    @property
    def relative_error(self) -> float:
        return abs(self.u_norm_hz - self.reference_u_norm_hz) / self.reference_u_norm_hz


def scaled_gains(gains: GainSet, controller: str, scale: float) -> GainSet:
    """``gains`` with the tuned controller's groups multiplied by ``scale``."""
    if controller == "gc":
        g = gains.gc
        return dataclasses.replace(
            gains,
            gc=dataclasses.replace(
                g,
                **{
                    f.name: tuple(scale * x for x in getattr(g, f.name))
                    for f in dataclasses.fields(g)
                },
            ),
        )
    if controller == "fc":
        return dataclasses.replace(
            gains,
            fc=dataclasses.replace(gains.fc, q_diag=tuple(scale * x for x in gains.fc.q_diag)),
        )
    raise ValueError(f"effort matching tunes fc or gc, not {controller!r}")


def match_effort(
    controller: str,
    reference: str = "hc",
    task: str = "nt01",
    gains: str = "numerical",
    duration_s: float | None = None,
    rtol: float = 1e-3,
    bracket: tuple[float, float] = (0.05, 20.0),
    reference_derivatives: str = "smooth",
    **run_options: object,
) -> TuneResult:
    """Find the gain scale of ``controller`` whose ``u_norm_hz`` matches ``reference``'s.

    The default reference policy is ``smooth``: with step references the HC's effort is set by
    the impulse its filtered w_d derivative gives on each step, which no FC gain reproduces
    (measured: FC reaches at most 107.70 Hz against the HC's 108.01 Hz on NT01).  The scale
    starts at 1 (the given gains); if that already matches within ``rtol`` it is kept, else
    ``brentq`` searches ``bracket``, or, without a sign change there, a bounded search on
    log(scale) minimises the mismatch.
    """
    import math
    import tempfile
    from pathlib import Path

    from flightstack.control.gains import gains_to_toml

    base = load_gains(gains)
    common = dict(
        task=task, duration_s=duration_s, reference_derivatives=reference_derivatives, **run_options
    )
    ref = run_closed_loop(RunConfig(controller=reference, gains=gains, **common))  # type: ignore[arg-type]
    if ref.kpi is None:
        raise RuntimeError(
            f"the reference run ({reference} on {task}) produced no KPIs: {ref.diverged}"
        )
    target = ref.kpi.u_norm_hz
    evals = 0
    with tempfile.TemporaryDirectory() as d:

        def effort(scale: float) -> float:
            nonlocal evals
            evals += 1
            path = Path(d) / f"g{evals}.toml"
            path.write_text(gains_to_toml(scaled_gains(base, controller, scale)))
            r = run_closed_loop(RunConfig(controller=controller, gains=str(path), **common))  # type: ignore[arg-type]
            if r.kpi is None or r.diverged:
                return float("inf")
            return r.kpi.u_norm_hz - target

        f1 = effort(1.0)
        scale = 1.0
        if abs(f1) > rtol * target:
            lo, hi = bracket
            f_lo, f_hi = effort(lo), effort(hi)
            if f_lo * f_hi < 0:
                scale = scipy.optimize.brentq(effort, lo, hi, xtol=1e-6, rtol=1e-6, maxiter=60)
            else:
                res = scipy.optimize.minimize_scalar(
                    lambda x: abs(effort(math.exp(x))),
                    bounds=(math.log(lo), math.log(hi)),
                    method="bounded",
                    options={"xatol": 1e-3, "maxiter": 40},
                )
                scale = math.exp(res.x)
                best = effort(scale)
                if abs(best) > rtol * target:
                    raise RuntimeError(
                        f"cannot match: over gain scales [{lo}, {hi}] the effort of {controller} stays between "
                        f"{min(f_lo, f_hi, f1) + target:.4f} and {max(f_lo, f_hi, f1) + target:.4f} Hz "
                        f"(closest {best + target:.4f}) while {reference} spends {target:.4f} Hz; try another "
                        "--reference-derivatives policy"
                    )
        final = effort(scale) + target
    result = TuneResult(scale, final, target, evals, scaled_gains(base, controller, scale))
    if result.relative_error > rtol:
        raise RuntimeError(
            f"effort matching stopped {100 * result.relative_error:.3f} % away (tolerance {100 * rtol} %)"
        )
    return result
