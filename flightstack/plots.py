"""Figures of the thesis' kinds: position and attitude tracking, tracking errors."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dynamics.frames import euler_zyx_from_quats  # noqa: E402
from flightstack.kpi import attitude_error_rad  # noqa: E402

_POS = ("x [m]", "y [m]", "z [m]")
_ATT = ("roll [deg]", "pitch [deg]", "yaw [deg]")


def _euler_deg(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return np.degrees(
        np.unwrap(euler_zyx_from_quats(q / np.linalg.norm(q, axis=1)[:, None]), axis=0)
    )


def tracking_figure(
    runs: Sequence[tuple[str, object]],
    path: str | Path,
    title: str = "",
    window_s: tuple[float, float] | None = None,
) -> Path:
    """Position/attitude against reference and the error norms, for one or more runs.

    ``runs`` holds (label, result) pairs where a result has ``t_s, p_W, q_WB, p_r, q_r``.
    """
    fig, axes = plt.subplots(4, 2, figsize=(12, 10), sharex=True)
    ref_drawn = False
    for label, r in runs:
        t = r.t_s  # type: ignore[attr-defined]
        sel = (
            np.ones_like(t, dtype=bool)
            if window_s is None
            else (t >= window_s[0]) & (t <= window_s[1])
        )
        if not np.any(sel):
            continue
        t = t[sel]
        p, pr = r.p_W[sel], r.p_r[sel]  # type: ignore[attr-defined]
        e, er = _euler_deg(r.q_WB[sel]), _euler_deg(r.q_r[sel])  # type: ignore[attr-defined]
        for i in range(3):
            if not ref_drawn:
                axes[i, 0].plot(t, pr[:, i], "k--", lw=1.2, label="reference")
                axes[i, 1].plot(t, er[:, i], "k--", lw=1.2, label="reference")
            axes[i, 0].plot(t, p[:, i], lw=1.0, label=label)
            axes[i, 1].plot(t, e[:, i], lw=1.0, label=label)
            axes[i, 0].set_ylabel(_POS[i])
            axes[i, 1].set_ylabel(_ATT[i])
        ref_drawn = True
        axes[3, 0].semilogy(
            t, np.maximum(np.linalg.norm(p - pr, axis=1), 1e-9), lw=1.0, label=label
        )
        ea = np.degrees(attitude_error_rad(r.q_WB[sel], r.q_r[sel]))  # type: ignore[attr-defined]
        axes[3, 1].semilogy(t, np.maximum(ea, 1e-9), lw=1.0, label=label)
    axes[3, 0].set_ylabel("|e_p| [m]")
    axes[3, 1].set_ylabel("e_a [deg]")
    for ax in axes[3]:
        ax.set_xlabel("t [s]")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
