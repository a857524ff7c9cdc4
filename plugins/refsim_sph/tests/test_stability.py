"""The local leap-frog bound (``Simulation.stability``) and the SPH divergence with crowded proppant.

Mechanism (issue 13): a fluid particle in a gap between two disks is damped more strongly than a
bulk particle (a member that sees mostly that one particle mirrors its velocity, doubling the pair's
viscous coupling) and is held by the contact (14); each share was within its own global limit, but
together they crossed the bound ``2 gamma dt + omega^2 dt^2 < 4`` of the kick-drift-kick step.  It
shows where the viscous limit sets dt (N >~ 1.4e4 at the paper's viscosity).  At N = 1600 the same
regime is reached with five times the viscosity (the ratio of the viscous to the sound limit then is
that of N = 4e4), which makes the regression test cheap.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

import refsim
import refsim_sph.method as sph_method
import refsim_sph.params as P
from refsim.registry import get_method
from refsim.simulation import DivergenceError
from refsim.state import FLUID, PROPPANT


@pytest.fixture
def viscous_small_n(monkeypatch, tmp_path):
    """N = 1600 with 5x the viscosity: the time step is viscous-limited as at N = 4e4."""
    monkeypatch.setenv("REFSIM_CACHE", str(tmp_path / "cache"))
    orig = P.sph_parameters

    def five_nu(n, body_force=None):
        p = orig(n, body_force)
        return replace(p, nu=p.nu * 5.0, mu0=p.mu0 * 5.0)
    monkeypatch.setattr(P, "sph_parameters", five_nu)

    def build(seed, cfl=None, check=True):
        if cfl is not None:
            monkeypatch.setattr(P, "CFL_VISCOUS", cfl)
        if not check:                  # neither the local step limit nor the sub-steps
            monkeypatch.setattr(sph_method, "LOCAL_TARGET", math.inf)
        sc = refsim.make_scene(method="sph", n_particles=1600, concentration=0.3, seed=seed)
        sim = get_method("sph").build(sc, np.random.default_rng(seed))
        if not check:
            sim.stability_every = 0
        return sim
    return build


def test_crowded_proppant_diverges_without_the_local_bound(viscous_small_n):
    """The mechanism reproduced: Morris' viscous number 0.125 and no local check diverge within
    400 steps (all of seeds 0-4 did, at steps 50-390), and the watch names the violated bound."""
    sim = viscous_small_n(3, cfl=0.125, check=False)
    assert sim.stability()["S"] > 3.5
    with pytest.raises(DivergenceError) as err:
        sim.run(600)
    assert "leap-frog bound" in err.value.hint and "viscous damping" in err.value.hint
    assert all(type(p) is int for p in err.value.particles) and len(err.value.particles) <= 5


@pytest.mark.parametrize("cfl", [None, pytest.param(0.125, marks=pytest.mark.slow)])
def test_crowded_proppant_stable_with_the_local_bound(viscous_small_n, cfl):
    """Today's defaults (viscous number 0.1, the start's local step limit and the local check), and
    the local limit and check alone at 0.125 (the limit then sets the step), run the same scene
    1500 steps with the watch quiet."""
    sim = viscous_small_n(3, cfl=cfl)
    seen = set()
    for _ in range(300):
        sim.run(5)
        seen.add(sim.substeps)
    assert np.isfinite(sim.state.v).all()
    assert sim.stability(sim.dt / sim.substeps)["S"] <= 3.2 + 1e-9
    lim = sim.info.parameters["dt_limits"]
    if cfl == 0.125:                   # the start's local limit sets the step, below the viscous one
        assert sim.dt == lim["local"] < lim["viscous"]


def test_stable_step_is_where_the_worst_particle_meets_the_bound(viscous_small_n):
    """``stable_step(T)`` solves ``2 gamma dt + omega^2 dt^2 = T`` for the worst particle."""
    sim = viscous_small_n(3, cfl=0.125)
    for target in (2.0, 3.0, 3.2):
        dt = sim.stable_step(target)
        assert sim.stability(dt)["S"] == pytest.approx(target, rel=1e-9)
        assert sim.stability(1.01 * dt)["S"] > target
    assert sim.stable_step(math.inf) == math.inf


def test_default_step_with_proppant_obeys_the_local_limit_of_the_start(viscous_small_n):
    """Where the viscous limit sets dt, fluid touching two members starts above the sub-step
    threshold (S = 3.6 here at 0.125): the default step is the start's local limit instead, every
    particle at most at LOCAL_TARGET, and the run needs no sub-steps (it took 2 for every step)."""
    sim = viscous_small_n(3, cfl=0.125)
    assert sim.stability()["S"] == pytest.approx(sph_method.LOCAL_TARGET, rel=1e-9)
    sim.run(200)
    assert sim.substeps == 1
    old = viscous_small_n(3, cfl=0.125, check=False)
    assert old.stability()["S"] > 3.2 and old.stability()["substeps"] == 2


@pytest.mark.slow
def test_local_step_limit_does_not_bias_the_flow(viscous_small_n):
    """The same start run with the local limit (no sub-steps, step 0.163) and with two sub-steps of
    the viscous limit (0.104 each): the fluid's mean velocity agrees to 1e-3 over 200 time units
    (measured 1.6e-4 at every time up to 400: the step is not what limits the accuracy)."""
    series = {}
    for check in (True, False):
        sim = viscous_small_n(3, cfl=0.125, check=check)
        if not check:
            sim.stability_every = 5                # sub-steps, as before the local limit
        fl = sim.state.kind == FLUID
        t, v = [], []
        while sim.time < 200.0:
            sim.run(5)
            t.append(sim.time)
            v.append(sim.state.v[fl, 0].mean())
        series[check] = (np.array(t), np.array(v), sim.substeps)
    (tb, vb, kb), (ta, va, ka) = series[True], series[False]
    assert kb == 1 and ka == 2
    ref = np.interp(tb, ta, va)
    assert np.max(np.abs(vb - ref)) < 1e-3 * np.max(np.abs(ref))


def _numerical(sim, i, what, d, eps, model=None):
    """-d a_i,d / d (x or v)_i,d by central differences (other particles fixed), of all forces or
    of ``sim.forces[model]`` alone."""
    st = sim.state
    arr = st.x if what == "x" else st.v
    out = []
    for s in (+1, -1):
        arr[i, d] += s * eps
        sim.needs_forces = True
        if model is None:
            sim.compute_forces()
        else:
            pairs = sim.nlist.update(st, sim.box)
            st.f[:] = 0.0
            fm = sim.forces[model]
            fm.add_forces(st, pairs, pairs.select(model, st.kind, fm.kinds))
        out.append(st.f[i, d] / st.m[i])
        arr[i, d] -= s * eps
    sim.needs_forces = True
    return -(out[0] - out[1]) / (2 * eps)


def test_local_rates_are_the_linearised_forces(tmp_path, monkeypatch):
    """The reported damping (SPH viscous term with mirrored members) and contact stiffness (14)
    equal the derivatives of the forces for fluid particles next to members, to 1e-5."""
    monkeypatch.setenv("REFSIM_CACHE", str(tmp_path / "cache"))
    sc = refsim.make_scene(method="sph", n_particles=900, concentration=0.2, seed=1)
    sim = get_method("sph").build(sc, np.random.default_rng(1))
    sim.run(3)
    st = sim.state
    sph, spline = sim.forces
    pairs = sim.nlist.update(st, sim.box)
    sim.compute_forces()
    gamma, _ = sph.local_rates(st, pairs, pairs.select(0, st.kind, sph.kinds))
    _, omega2 = spline.local_rates(st, pairs, pairs.select(1, st.kind, spline.kinds))
    close = pairs.r2 < sim.info.parameters["a"] ** 2
    ki, kj = st.kind[pairs.i], st.kind[pairs.j]
    touching = np.unique(np.concatenate([pairs.i[close & (ki == FLUID) & (kj == PROPPANT)],
                                         pairs.j[close & (kj == FLUID) & (ki == PROPPANT)]]))
    assert len(touching) >= 2
    # damping: the viscous force is linear in v_i, so the difference is exact up to round-off;
    # the shear factors and densities do not depend on v
    for i in touching[:4]:
        for d in (0, 1):
            num = _numerical(sim, i, "v", d, 1e-4)
            assert gamma[i, d] == pytest.approx(num, rel=1e-5)
    # stiffness: the spline force alone
    a = sim.info.parameters["a"]
    for i in touching[:4]:
        for d in (0, 1):
            num = _numerical(sim, i, "x", d, 1e-6 * a, model=1)
            assert omega2[i, d] == pytest.approx(num, rel=1e-4, abs=1e-6 * abs(num) + 1e-9)
