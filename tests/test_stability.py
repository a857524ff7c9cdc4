"""The local leap-frog bound (``Simulation.stability``) and the SPH divergence with crowded proppant.

Mechanism (issue 13): a fluid particle in a gap between two disks is damped more strongly than a
bulk particle (a member that sees mostly that one particle mirrors its velocity, doubling the pair's
viscous coupling) and is held by the contact (14); each share was within its own global limit, but
together they crossed the bound ``2 gamma dt + omega^2 dt^2 < 4`` of the kick-drift-kick step.  It
shows where the viscous limit sets dt (N >~ 1.4e4 at the paper's viscosity).  At N = 1600 the same
regime is reached with five times the viscosity (the ratio of the viscous to the sound limit then is
that of N = 4e4), which makes the regression test cheap.
"""
from dataclasses import replace

import numpy as np
import pytest

import refsim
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
    """Today's defaults (viscous number 0.1 and the local check), and the local check alone at
    0.125 (it sub-steps), run the same scene 1500 steps with the watch quiet."""
    sim = viscous_small_n(3, cfl=cfl)
    seen = set()
    for _ in range(300):
        sim.run(5)
        seen.add(sim.substeps)
    assert np.isfinite(sim.state.v).all()
    assert sim.stability(sim.dt / sim.substeps)["S"] <= 3.2 + 1e-9
    if cfl == 0.125:
        assert max(seen) >= 2          # the bound was crossed and sub-stepping took over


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
