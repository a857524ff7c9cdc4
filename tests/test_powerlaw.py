"""A power-law carrier (8) in SPH, checked against the closed forms (9)-(13) of section 2."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import refsim
import refsim_sph.params as P
from refsim import theory
from refsim.analysis import fit_power_law
from refsim.cli import main
from refsim.registry import get_method
from refsim.simulation import LeapFrog, Simulation
from refsim.state import FLUID
from refsim_sph.method import make_forces

from test_sph import small_channel


def power_law_force(par, n, M, gamma_0=1e-9, mu_max=1e9, **kw):
    forces = make_forces(par, 0.99 * par.rho_nominal, False, **kw)
    forces[0].power_law = {"n": n, "M": M, "gamma_0": gamma_0, "mu_max": mu_max}
    return forces


@pytest.mark.parametrize("shear, strain", [(0.03, 0.0), (-0.02, 0.01), (0.0, 0.015)])
def test_shear_rate_is_exact_for_a_linear_flow_on_a_jittered_lattice(shear, strain):
    """The corrected SPH velocity gradient gives gamma_dot = sqrt(2 D:D) of a linear field exactly
    (1e-10) for every particle whose kernel does not reach the periodic seam."""
    ch, par = small_channel(n=900, c=0.0, seed=4, periodic=True, jitter=0.2)
    s = ch.state
    s.v[:, 0] = shear * s.x[:, 1] + strain * s.x[:, 0]
    s.v[:, 1] = -strain * s.x[:, 1]
    forces = power_law_force(par, 0.6, 0.1)
    sim = Simulation(s, ch.box, forces, LeapFrog(0.01), skin=0.3 * par.a)
    sim.compute_forces()
    h = par.a_cut
    L = ch.box.lx
    inner = (s.x[:, 0] > h) & (s.x[:, 0] < L - h) & (s.x[:, 1] > h) & (s.x[:, 1] < L - h)
    assert inner.sum() > 300
    exact = math.sqrt(2 * (2 * strain ** 2) + shear ** 2)
    assert np.allclose(forces[0].shear_rate[inner], exact, rtol=1e-10, atol=1e-14)
    mu = forces[0].mu[inner]
    assert np.allclose(mu, 0.1 * (exact ** 2 + 1e-18) ** (0.5 * (0.6 - 1)), rtol=1e-9)


@pytest.mark.property
@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.floats(0.4, 1.8), jitter=st.floats(0.0, 0.2))
def test_power_law_carrier_conserves_momentum(seed, n, jitter):
    """Local viscosities enter (19) through the symmetric harmonic mean: momentum stays exact (1e-12)."""
    ch, par = small_channel(n=196, c=0.0, seed=seed, periodic=True, jitter=jitter)
    forces = power_law_force(par, n, par.mu0, gamma_0=1e-3, mu_max=50 * par.mu0)
    dt = 0.5 * min(P.dt_limits(par, proppant=False).values()) / 50
    sim = Simulation(ch.state, ch.box, forces, LeapFrog(dt), skin=0.3 * par.a)
    p0 = sim.momentum()
    scale = float(np.sum(ch.state.m[:, None] * np.abs(ch.state.v)))
    sim.run(30)
    assert np.all(np.isfinite(ch.state.x))
    assert np.abs(sim.momentum() - p0).max() <= 1e-12 * scale


def test_time_step_follows_the_largest_local_viscosity():
    m = get_method("sph")
    base = refsim.make_scene(method="sph", n_particles=2500)
    thin = base.replace(carrier="power-law", behavior_index=0.5)
    thick = base.replace(carrier="power-law", behavior_index=1.4)
    par = m.parameters(thin)
    assert par.mu_max == pytest.approx(par.consistency * par.shear_floor ** (0.5 - 1), rel=1e-12)
    assert par.mu_wall == pytest.approx(par.mu0, rel=1e-12)       # the wall-matched default M
    dt, lim = m.time_step(thin)
    assert lim["viscous"] == pytest.approx(P.CFL_VISCOUS * par.h_eff ** 2 * par.rho_nominal / par.mu_max)
    assert dt == min(lim.values()) < m.time_step(base)[0]
    par14 = m.parameters(thick)
    assert par14.mu_max == pytest.approx(par14.consistency * (3 * par14.wall_shear_rate) ** 0.4, rel=1e-12)


def test_carrier_fields_are_validated(tmp_path, capsys):
    assert main(["run", "--method", "pd", "--carrier", "power-law", "--behavior-index", "0.5",
                 "--out", str(tmp_path / "a")]) == 2
    assert main(["run", "--method", "sph", "--behavior-index", "0.5", "--out", str(tmp_path / "b")]) == 2
    assert main(["run", "--method", "sph", "--carrier", "power-law", "--behavior-index", "0.1",
                 "--out", str(tmp_path / "c")]) == 2
    assert main(["run", "--method", "sph", "--carrier", "power-law", "--consistency", "-1",
                 "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 4 and all(e.startswith("refsim: error:") for e in err)
    assert not any(tmp_path.iterdir())
    with pytest.raises(refsim.SceneError, match="no closed form"):
        refsim.make_scene(method="analytic", carrier="power-law", behavior_index=0.5, concentration=0.1)


@pytest.mark.parametrize("n", [0.5, 1.0, 1.4])
def test_analytic_power_law_carrier_is_9_and_10(n):
    r = refsim.run(method="analytic", n_particles=2500, carrier="power-law", behavior_index=n, consistency=0.2)
    assert r.v_av == pytest.approx(theory.v_average(r.f_p, r.channel_width, 0.2, n), rel=1e-14)
    assert np.mean(r.profile["v"]) == pytest.approx(r.v_av, rel=1e-12)     # exact layer means of (9)
    assert r.v_max == pytest.approx(theory.v_max(r.f_p, r.channel_width, 0.2, n), rel=1e-14)


# --------------------------------------------------------------------------- against (9)-(13)
def _profile_error(r):
    p, w = r.parameters, r.channel_width
    y, v = np.asarray(r.profile["y"]), np.asarray(r.profile["v"])
    exact = theory.poiseuille_profile(y - w / 2, w, r.f_p, p["consistency"], p["behavior_index"])
    vm = theory.v_max(r.f_p, w, p["consistency"], p["behavior_index"])
    return float(np.sqrt(np.mean((v - exact) ** 2)) / vm)


@pytest.mark.slow
@pytest.mark.parametrize("n", [0.5, 0.7, 1.0, 1.4])
def test_sph_power_law_channel_flow_is_9_and_10(tmp_cache, n):
    """N = 900 (30 rows, one layer per row), c = 0, from (9), run until the start-up mismatch has
    decayed to rtol/4 (rtol 0.01): the steady profile is (9) to 2 % RMS of v_m and v_av is (10) to 2 %
    (measured by `refsim reproduce powerlaw --quick`: RMS 1.2, 0.34 % and v_av -1.6, -0.5 % at
    n = 0.5, 0.7; the discretisation error of the strongly varying viscosity near the centre line of
    n = 0.5 at 30 rows; it falls with N, see docs/theory.md)."""
    r = refsim.run(method="sph", n_particles=900, carrier="power-law", behavior_index=n, n_layers=30, rtol=0.01)
    p = r.parameters
    assert _profile_error(r) < 0.02
    assert r.v_av == pytest.approx(theory.v_average(r.f_p, r.channel_width, p["consistency"], n), rel=0.02)


@pytest.mark.slow
def test_fit_13_recovers_n_and_M_of_the_carrier(tmp_cache):
    """v_av at four body forces (v_av doubling from one to the next: f_p by 2^n) fitted by (13): n within
    0.02, M within 2 %."""
    n, M = 0.6, None
    f_p, v_av, w = [], [], None
    for g in 2e-4 * 2.0 ** (n * (np.arange(4) - 2)):
        if M is None:
            M = get_method("sph").parameters(refsim.make_scene(method="sph", n_particles=900, carrier="power-law",
                                                               behavior_index=n, body_force=2e-4)).consistency
        r = refsim.run(method="sph", n_particles=900, carrier="power-law", behavior_index=n, consistency=M,
                       body_force=g)
        f_p.append(r.f_p)
        v_av.append(r.v_av)
        w = r.channel_width
    fit = fit_power_law(f_p, v_av, w)
    assert fit.n == pytest.approx(n, abs=0.02)
    assert fit.M == pytest.approx(M, rel=0.02)


@pytest.mark.slow
def test_sph_power_law_n05_at_2500_is_9_to_1_percent(tmp_cache):
    """The hardest case, n = 0.5, at N = 2500 (50 rows, one layer each), rtol 0.01: the steady profile
    is (9) to 1 % RMS of v_m and v_av is (10) to 1 % (measured 0.56 % and -0.68 %; 82 000 steps,
    about 5 CPU minutes)."""
    r = refsim.run(method="sph", n_particles=2500, carrier="power-law", behavior_index=0.5, n_layers=50, rtol=0.01)
    p = r.parameters
    assert _profile_error(r) < 0.01
    assert r.v_av == pytest.approx(theory.v_average(r.f_p, r.channel_width, p["consistency"], 0.5), rel=0.01)
