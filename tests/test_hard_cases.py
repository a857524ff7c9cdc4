"""Hard cases, each with its stated outcome: stable, or a clear error before or during the run.

| case                                   | pd                               | sph                       |
| -------------------------------------- | -------------------------------- | ------------------------- |
| c = 0.3, disks nearly touching         | stable, no overlap, no wall cross | stable                   |
| a disk touching a wall at the start    | stable                           | stable                    |
| a disk inside a wall at the start      | SceneError before any work       | SceneError                |
| Re ~ 300 (body force x 10)             | stable (Ma ~ 0.6, still laminar) | SceneError: Mach > 0.3    |
| dt at the stability limit              | stable                           | stable                    |
| dt 20% above the limit                 | SceneError before any work       | SceneError                |
| one disk in a tiny box                 | stable                           | stable                    |
| N so small that R/a < 1.5              | SceneError (n_particles/radius)  | SceneError                |
| a time step far beyond any limit       | DivergenceError naming the step  | (rejected up front)       |
"""
import math

import numpy as np
import pytest

import refsim
from refsim.registry import get_method
from refsim.simulation import DivergenceError


def build(**kw):
    sc = refsim.make_scene(**kw)
    return sc, get_method(sc.method).build(sc, np.random.default_rng(sc.seed))


def run_steps(sim, n):
    sim.run(n)
    assert np.isfinite(sim.state.x).all() and np.isfinite(sim.state.v).all()
    if sim.bodies is not None and sim.bodies.n > 1:
        gap, _, _ = sim.bodies.min_gap(sim.box)
        assert gap > -sim.info.overlap_tolerance
    lo, hi = sim.info.y_bounds
    y = sim.state.x[sim.state.mobile, 1]
    assert (y > lo).all() and (y < hi).all()


def pair_touching(w, R, a):
    """Two disks whose surfaces are a quarter spacing apart, mid-channel."""
    return [(0.3 * w, 0.5 * w), (0.3 * w + 2 * R + 0.25 * a, 0.5 * w)]


@pytest.mark.slow
@pytest.mark.parametrize("method", ["pd", "sph"])
def test_dense_nearly_touching_is_stable(method):
    sc, sim = build(method=method, concentration=0.3, n_particles=1600, seed=2, steps=1)
    run_steps(sim, 300)


@pytest.mark.parametrize("method", ["pd", pytest.param("sph", marks=pytest.mark.slow)])
def test_disks_nearly_touching_and_touching_a_wall(method):
    n = 1600
    sc, sim = build(method=method, n_particles=n, seed=0, steps=1)
    w = sim.info.channel_width
    R = 0.05 * w
    a = sim.info.parameters.get("a")
    cent = pair_touching(w, R, a) + [(0.7 * w, R + 0.05 * a)]      # third disk touches the bottom wall
    sc, sim = build(method=method, n_particles=n, seed=0, steps=1, proppant=cent)
    run_steps(sim, 150)


@pytest.mark.parametrize("method", ["pd", "sph"])
def test_disk_inside_a_wall_rejected(method):
    with pytest.raises(refsim.SceneError, match="proppant"):
        build(method=method, n_particles=1600, proppant=[(10.0, 0.5)], steps=1)


def test_high_reynolds_pd_stable():
    sc, sim = build(method="pd", n_particles=1600, seed=0, steps=1)
    g0 = sim.info.parameters["g0"]
    sc, sim = build(method="pd", n_particles=1600, seed=0, steps=1, body_force=10 * g0)
    run_steps(sim, 300)


def test_high_reynolds_sph_rejected_for_mach():
    with pytest.raises(refsim.SceneError, match="Mach"):
        build(method="sph", n_particles=1600, body_force=10 * 2.0e-4, steps=1)


def test_pd_time_step_limit():
    from refsim_pd import params as P
    sc, sim = build(method="pd", n_particles=1600, seed=0, steps=1, dt_factor=P.DT_MAX_OVER_TSTAR)
    run_steps(sim, 300)
    with pytest.raises(refsim.SceneError, match="dt_factor"):
        build(method="pd", n_particles=1600, steps=1, dt_factor=1.2 * P.DT_MAX_OVER_TSTAR)


def test_sph_time_step_limit():
    m = get_method("sph")
    sc = refsim.make_scene(method="sph", n_particles=1600, steps=1)
    dt, lim = m.time_step(sc, m.parameters(sc))
    dt_max = min(lim.values())
    sc, sim = build(method="sph", n_particles=1600, seed=0, steps=1, dt=dt_max)
    run_steps(sim, 300)
    with pytest.raises(refsim.SceneError, match="dt"):
        build(method="sph", n_particles=1600, steps=1, dt=1.2 * dt_max)


@pytest.mark.parametrize("method", ["pd", "sph"])
def test_single_disk_in_a_tiny_box(method):
    # R/a = (R/w) sqrt(N): 0.12 * 20 = 2.4 at N = 400
    sc, sim = build(method=method, n_particles=400, seed=0, steps=1, radius_ratio=0.12,
                    proppant=[(5.0, 0.5 * 19.6)] if method == "pd" else [(5.0, 10.0)])
    assert sim.bodies.n == 1
    run_steps(sim, 200)


@pytest.mark.parametrize("method", ["pd", "sph"])
def test_too_few_particles_for_a_disk(method):
    with pytest.raises(refsim.SceneError) as e:
        build(method=method, n_particles=400, concentration=0.1, steps=1)
    assert "1.5" in str(e.value)


def test_divergence_from_an_absurd_time_step_is_caught():
    sc, sim = build(method="pd", n_particles=400, seed=0, steps=1)
    sim.integrator.dt *= 50.0
    # the blow-up is the point: its overflow and NaN warnings are expected, not failures
    with pytest.raises(DivergenceError) as e, np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        sim.run(200)
    assert e.value.step <= 200 and "likely cause" in str(e.value)


def test_sph_density_out_of_band_is_caught():
    """Squeezing the fluid into half its area doubles the density: the watch names it."""
    sc, sim = build(method="sph", n_particles=400, seed=0, steps=1)
    sim.run(10)
    fl = sim.state.kind == 0
    w = sim.info.channel_width
    sim.state.x[fl, 0] *= 0.5           # all fluid into the left half of the channel
    sim.needs_forces = True
    sim.compute_forces()
    with pytest.raises(DivergenceError, match="outside"):
        sim.watch()
    assert sim.step_count == 10         # put back to the last good state
    assert sim.state.x[fl, 0].max() > 0.6 * w
