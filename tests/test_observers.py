"""Observers (refsim.observers) record what they claim.

Contracts: ``VelocityProfile`` is the mean x velocity of the mobile particles in each of
``n_layers`` equal layers of [0, w] (fixed particles and particles outside the channel not
counted), averaged over closed blocks after ``t_from`` with the per-block standard error;
``COMVelocity`` is the centre-of-mass velocity (figure 4), which under a uniform body force g in a
periodic box grows as v(0) + g t exactly; ``ProppantSpread`` is mean |2 y / w - 1| of the disks;
an observer runs every ``interval`` whole steps.
"""
from types import SimpleNamespace

import numpy as np
import pytest

from refsim.box import Box
from refsim.observers import COMVelocity, ProppantSpread, VelocityProfile
from refsim.simulation import LeapFrog, Simulation
from refsim.state import FLUID, WALL, ParticleState

from toys import Toy


def channel_sim(field, w=10.0, n=4000, seed=0):
    """Particles uniform in a box a bit wider than the channel [0, w], a row of walls (moving at 99,
    which must not count), velocities v_x = field(y); no forces (the sim is observed, not stepped)."""
    rng = np.random.default_rng(seed)
    y = rng.uniform(-0.1 * w, 1.1 * w, n)
    x = np.column_stack([rng.uniform(0, w, n), y])
    kind = np.where(np.arange(n) < 50, WALL, FLUID)
    v = np.column_stack([field(y), rng.normal(size=n)])
    v[kind == WALL, 0] = 99.0
    st = ParticleState(x=x, v=v, m=1.0, kind=kind)
    return Simulation(st, Box(w, -0.2 * w, 1.2 * w), [], LeapFrog(0.1))


def _layer_means(sim, w, n_layers):
    s = sim.state
    out = []
    for k in range(n_layers):
        lo, hi = k * w / n_layers, (k + 1) * w / n_layers
        sel = s.mobile & (s.x[:, 1] >= lo) & (s.x[:, 1] < hi)
        out.append(s.v[sel, 0].mean())
    return np.array(out)


def test_profile_of_a_known_field_is_its_layer_means():
    w, n_layers = 10.0, 8
    sim = channel_sim(lambda y: 0.3 + 2.0 * y * (w - y) / w ** 2, w)
    prof = VelocityProfile(w, n_layers, block=5)
    for k in range(10):
        sim.time = 0.1 * (k + 1)
        prof(sim)
    y, v, err = prof.average()
    assert np.allclose(y, (np.arange(n_layers) + 0.5) * w / n_layers)
    assert np.allclose(v, _layer_means(sim, w, n_layers), rtol=1e-12)
    assert np.allclose(err, 0.0, atol=1e-12)                          # a steady field: blocks agree
    prof.snapshot(sim)
    assert prof.snapshots[-1]["time"] == pytest.approx(1.0)
    assert np.allclose(prof.snapshots[-1]["v"], v, rtol=1e-12)


def test_profile_averages_only_the_blocks_after_t_from():
    w = 10.0
    sim = channel_sim(lambda y: np.ones_like(y), w)
    prof = VelocityProfile(w, 4, block=2)
    for k, u in enumerate([1.0, 1.0, 3.0, 3.0, 5.0, 5.0, 7.0]):      # the last call leaves a block open
        sim.state.v[sim.state.kind == FLUID, 0] = u
        sim.time = float(k + 1)
        prof(sim)
    assert prof.block_t == [2.0, 4.0, 6.0]
    _, v, err = prof.average(t_from=3.0)                               # blocks ending at 4 and 6
    assert np.allclose(v, 4.0, rtol=1e-12)
    assert np.allclose(err, 1.0, rtol=1e-12)                           # std(3, 5) / sqrt(2)
    _, v, err = prof.average()
    assert np.allclose(v, 3.0, rtol=1e-12) and np.allclose(err, 2.0 / np.sqrt(3), rtol=1e-12)
    _, v, _ = prof.average(t_from=100.0)                               # nothing after: all blocks
    assert np.allclose(v, 3.0, rtol=1e-12)
    empty = VelocityProfile(w, 4, block=50)
    empty(sim)
    _, v, err = empty.average()                                        # no closed block: the open one
    assert np.allclose(v, 7.0) and np.isnan(err).all()


def test_particles_outside_the_channel_or_not_finite_are_not_binned():
    w = 10.0
    sim = channel_sim(lambda y: np.where((y >= 0) & (y < w), 1.0, 50.0), w)
    sim.state.x[60:70, 1] = np.nan
    sim.state.v[60:70, 0] = 1e6
    prof = VelocityProfile(w, 5, block=1)
    with np.errstate(invalid="raise"):
        prof(sim)
    assert np.allclose(prof.average()[1], 1.0, rtol=1e-12)
    assert prof.block_cnt[0].sum() == np.count_nonzero(sim.state.mobile & (sim.state.x[:, 1] >= 0)
                                                       & (sim.state.x[:, 1] < w))


def test_com_velocity_grows_as_g_t_under_a_body_force():
    g = 1e-3
    toy = Toy().build(SimpleNamespace(n_particles=400, concentration=0.0, proppant=None), np.random.default_rng(1))
    model = toy.forces[0]
    rng = np.random.default_rng(2)
    a = model.a
    grid = (np.arange(10) + 0.5) * a
    x = np.stack(np.meshgrid(grid, grid), -1).reshape(-1, 2)
    st = ParticleState(x=x, v=rng.normal(scale=0.05, size=x.shape), m=rng.uniform(5, 10, len(x)), kind=FLUID)
    sim = Simulation(st, Box(10 * a, 0.0, 10 * a, periodic_y=True), [model], LeapFrog(toy.dt), body_force=g,
                     skin=0.3 * a)
    v0 = sim.com_velocity()[0]
    com = COMVelocity()
    sim.attach(com, 4)
    sim.run(40)
    t, v = com.arrays()
    assert np.allclose(t, toy.dt * np.arange(4, 41, 4), rtol=1e-13)
    assert np.allclose(v, v0 + g * t, rtol=0, atol=1e-14)
    assert g * t[-1] > 1e4 * 1e-14                                     # the growth is resolved
    with pytest.raises(ValueError, match="interval"):
        sim.attach(com, 0)


def test_proppant_spread_is_the_mean_distance_from_the_centre_line_in_half_widths():
    w = 8.0
    spread = ProppantSpread(w)
    for ys, expected in (([4.0, 4.0], 0.0), ([0.0, 8.0], 1.0), ([2.0, 4.0, 7.0], (0.5 + 0.0 + 0.75) / 3)):
        spread(SimpleNamespace(bodies=SimpleNamespace(pos=np.column_stack([np.zeros(len(ys)), ys]))))
        assert spread.v[-1] == pytest.approx(expected, rel=1e-14, abs=1e-15)
    assert len(spread.v) == 3
