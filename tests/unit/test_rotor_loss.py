"""Rotor loss (dynamics.rotor_loss): the papers' two cases, a linear programme as the
independent check, and HR01 through the command line."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from dynamics.allocation import force_matrix, moment_matrix
from dynamics.rotor_loss import analyse_loss, max_force_along, max_static_force, rotor_loss_table

KF, KM_RATIO, ARM = 1.0, 0.02, 0.3


def _turn(v: np.ndarray, about: np.ndarray, angle: float) -> np.ndarray:
    """``v`` turned by ``angle`` about the unit axis ``about`` (Rodrigues)."""
    c, s = math.cos(angle), math.sin(angle)
    return v * c + np.cross(about, v) * s + about * float(about @ v) * (1 - c)


def _star(alpha_deg: float, beta_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """F and M of a star hexarotor: arms 60 deg apart, alternate spins, each rotor tilted by
    +-alpha about its arm (alternating) and then beta about the arm's tangent (Michieletto et
    al.'s generically tilted star; both 0: the collinear one)."""
    F, M = [], []
    for k in range(6):
        a = math.radians(60 * k)
        radial = np.array([math.cos(a), math.sin(a), 0.0])
        tangent = np.array([-math.sin(a), math.cos(a), 0.0])
        p = ARM * radial
        t = math.radians(alpha_deg) * (1 if k % 2 == 0 else -1)
        axis = _turn(_turn(np.array([0.0, 0.0, 1.0]), radial, t), tangent, math.radians(beta_deg))
        spin = 1 if k % 2 == 0 else -1
        F.append(KF * axis)
        M.append(KF * np.cross(p, axis) + spin * KM_RATIO * KF * axis)
    return np.array(F).T, np.array(M).T


U_MAX = np.ones(6)
WEIGHT = 3.0 * KF  # hover at half the rotors' thrust


def test_the_collinear_star_hovers_on_six_and_not_on_five():
    F, M = _star(0.0)
    full = analyse_loss(F, M, U_MAX, WEIGHT, ())
    assert (
        full.hoverable and full.margin == pytest.approx(2.0) and full.tilt_deg == pytest.approx(0.0)
    )
    for k in range(6):
        c = analyse_loss(F, M, U_MAX, WEIGHT, (k,))
        assert not c.hoverable_unbounded and not c.hoverable, k  # the papers' result
        assert c.rank_M == 3  # the moments are still independent: the positivity fails


def test_tilting_about_the_arms_alone_is_not_enough():
    """Alternate tilts about the arms only (alpha, no beta): the moments of the five left
    balance only with a rotor stopped, so no single loss is survived (the papers' point)."""
    F, M = _star(20.0)
    assert not any(analyse_loss(F, M, U_MAX, WEIGHT, (k,)).hoverable_unbounded for k in range(6))


def test_a_generically_tilted_star_survives_any_single_loss_leaning_over():
    F, M = _star(20.0, 10.0)
    for k in range(6):
        c = analyse_loss(F, M, U_MAX, WEIGHT, (k,))
        assert c.hoverable_unbounded, k
        assert c.margin > 1.0 and c.hoverable, (k, c.margin)
        assert 0.0 < c.tilt_deg < 45.0  # it hovers turned so that the force points up
    # rotational symmetry: every single loss has the same margin
    margins = [analyse_loss(F, M, U_MAX, WEIGHT, (k,)).margin for k in range(6)]
    assert min(margins) > 1.2
    assert np.ptp(margins) < 1e-9


@pytest.mark.parametrize(("alpha", "beta"), [(0.0, 0.0), (20.0, 0.0), (20.0, 10.0), (35.0, 20.0)])
def test_the_vertex_search_is_the_linear_programme_s_support(alpha, beta):
    """Along its own direction the LP (HiGHS) reaches exactly the largest force found; along
    any other it reaches no more (the largest force is the support's maximum)."""
    F, M = _star(alpha, beta)
    rng = np.random.default_rng(1)
    for lost in [(), (0,), (1,), (0, 3), (1, 2)]:
        keep = [i for i in range(6) if i not in lost]
        best = max_static_force(F[:, keep], M[:, keep], U_MAX[keep])
        if best.force_n == 0.0:
            assert (
                max_force_along(F[:, keep], M[:, keep], U_MAX[keep], np.array([0, 0, 1.0])) < 1e-9
            )
            continue
        lp = max_force_along(F[:, keep], M[:, keep], U_MAX[keep], best.direction_B)
        assert lp == pytest.approx(best.force_n, rel=1e-7)
        for _ in range(30):
            d = rng.standard_normal(3)
            d /= np.linalg.norm(d)
            assert max_force_along(F[:, keep], M[:, keep], U_MAX[keep], d) <= best.force_n * (
                1 + 1e-7
            )


def test_the_hover_command_balances_and_fits_the_rotors():
    F, M = _star(20.0, 10.0)
    c = analyse_loss(F, M, U_MAX, WEIGHT, (2,))
    u = c.hover_u(WEIGHT)
    keep = [i for i in range(6) if i != 2]
    np.testing.assert_allclose(M[:, keep] @ u, 0.0, atol=1e-9)
    np.testing.assert_allclose(F[:, keep] @ u, WEIGHT * c.hover.direction_B, atol=1e-9)
    assert np.all(u >= 0) and np.all(u <= U_MAX[keep] + 1e-12)


def test_hr01_and_the_command_line(hr01, hr01_path):
    cases = rotor_loss_table(hr01)
    assert len(cases) == 1 + 6 + 15
    F, M = force_matrix(hr01), moment_matrix(hr01)
    u_max = np.array([r.max_u_hz2 for r in hr01.rotors])
    for c in cases:
        keep = [i for i in range(6) if i not in c.lost]
        if c.hover.force_n > 0:
            lp = max_force_along(F[:, keep], M[:, keep], u_max[keep], c.hover.direction_B)
            assert lp == pytest.approx(c.hover.force_n, rel=1e-6), c.lost
    assert cases[0].hoverable and cases[0].rank_A == 6
    out = subprocess.run(
        [sys.executable, "-m", "flightstack", "inspect", str(hr01_path), "--rotor-loss", "--json"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout)
    assert [c["lost"] for c in info["cases"][:2]] == [[], [hr01.rotors[0].name]]
    text = subprocess.run(
        [sys.executable, "-m", "flightstack", "inspect", str(hr01_path), "--rotor-loss"],
        capture_output=True, text=True, timeout=120,
    ).stdout  # fmt: skip
    assert "rotor loss" in text and "margin" in text and len(text.splitlines()) >= 23


def test_pairs_are_every_combination():
    F, M = _star(20.0, 10.0)
    pairs = list(itertools.combinations(range(6), 2))
    ranks = {p: analyse_loss(F, M, U_MAX, WEIGHT, p).rank_A for p in pairs}
    assert all(r == 4 for r in ranks.values())  # four rotors: at most four wrench directions
