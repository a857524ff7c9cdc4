"""The run loop (refsim.simulation) on a fully periodic toy fluid around one multisphere disk.

Contracts: the body force (g of eq. 15) is the only external force, so the total momentum grows as
M g t to round-off, with or without sub-steps; the kick-drift-kick leap-frog is time reversible with
rigid bodies too; ``substeps = k`` is exactly k steps of dt/k while the clock and the observers see
whole steps; :meth:`Simulation.stability` picks the fewest sub-steps that meet STABILITY_TARGET and
refuses more than MAX_SUBSTEPS; a divergence puts the simulation back to its last good state, from
which (like from any snapshot) the run repeats to the bit.
"""
from types import SimpleNamespace

import numpy as np
import pytest

from refsim.box import Box
from refsim.rigid import RigidBodies, disk_members
from refsim.simulation import MAX_SUBSTEPS, STABILITY_TARGET, DivergenceError, LeapFrog, Simulation
from refsim.state import FLUID, PROPPANT, ParticleState

from toys import Toy


def periodic(seed=0, disk=True, body_force=0.0, dt_factor=1.0):
    """A jittered 12 x 12 lattice of toy fluid (a = f = 3, m = 9) in a fully periodic box, with one
    two-ring disk (R = 2.5 a) in its middle; thermal velocities ~ 0.1 (sound speed ~ 2.4)."""
    rng = np.random.default_rng(seed)
    toy = Toy().build(SimpleNamespace(n_particles=400, concentration=0.0, proppant=None), rng)
    model = toy.forces[0]                               # fluid-fluid, fluid-proppant spline (14)
    a, m = model.a, float(toy.state.m[0])
    n_side, a0 = 12, 0.98 * a
    L = n_side * a0
    g = (np.arange(n_side) + 0.5) * a0
    x = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2) + rng.uniform(-0.1, 0.1, (n_side ** 2, 2)) * a
    c, R = np.array([L / 2, L / 2]), 2.5 * a
    if disk:
        x = x[np.hypot(*(x - c).T) > R + 0.3 * a]
    nf = len(x)
    v = rng.normal(scale=0.1, size=(nf, 2))
    kind, body, mass, bodies = [FLUID] * nf, [-1] * nf, [m] * nf, None
    if disk:
        o = disk_members(R, a)
        M = 2 * m / a0 ** 2 * np.pi * R * R
        bodies = RigidBodies(members=nf + np.arange(len(o)), owner=np.zeros(len(o), int), offsets=o,
                             pos=c[None].copy(), vel=np.array([[0.03, -0.02]]), angle=np.zeros(1),
                             omega=np.array([0.01]), mass=np.array([M]), inertia=np.array([0.5 * M * R * R]),
                             radius=np.array([R]))
        x, v = np.vstack([x, np.zeros((len(o), 2))]), np.vstack([v, np.zeros((len(o), 2))])
        kind, body, mass = kind + [PROPPANT] * len(o), body + [0] * len(o), mass + [M / len(o)] * len(o)
    st = ParticleState(x=x, v=v, m=mass, kind=kind, body=body)
    box = Box(L, 0.0, L, periodic_y=True)
    if disk:
        bodies.place(st, box)
    return Simulation(st, box, [model], LeapFrog(dt_factor * toy.dt), bodies=bodies, body_force=body_force,
                      skin=0.3 * a)


def _scale(sim):
    s = sim.state
    return float(np.sum(s.m[sim.free_idx] * np.hypot(*s.v[sim.free_idx].T)) + sim.bodies.mass.sum())


@pytest.mark.parametrize("substeps", [1, 3])
def test_momentum_grows_by_the_body_force_only(substeps):
    g = 2e-3
    sim = periodic(1, body_force=g)
    sim.substeps = substeps
    M = sim.state.m[sim.free_idx].sum() + sim.bodies.mass.sum()
    P0 = sim.momentum()
    sim.run(150)
    expected = P0 + np.array([M * g * sim.time, 0.0])
    assert np.abs(sim.momentum() - expected).max() < 1e-12 * _scale(sim)
    assert M * g * sim.time > 1e3 * 1e-12 * _scale(sim)                 # the body force is seen


def _flip(sim):
    sim.state.v *= -1.0
    sim.bodies.vel *= -1.0
    sim.bodies.omega *= -1.0
    sim.bodies.place(sim.state, sim.box, positions=False)


def test_leapfrog_is_time_reversible_with_a_rigid_body():
    sim = periodic(2, body_force=1e-3)
    x0, X0, phi0 = sim.state.x.copy(), sim.bodies.pos.copy(), sim.bodies.angle.copy()
    sim.run(150)
    moved = np.abs(sim.box.displacement(sim.state.x - x0)).max()
    _flip(sim)                                          # a constant body force stays as it is
    sim.run(150)
    a = sim.forces[0].a
    assert moved > 0.1 * a
    assert np.abs(sim.box.displacement(sim.state.x - x0)).max() < 1e-10 * a
    assert np.abs(sim.box.displacement(sim.bodies.pos - X0)).max() < 1e-10 * a
    assert np.abs(sim.bodies.angle - phi0).max() < 1e-10


def test_substeps_are_k_steps_of_dt_over_k_on_the_whole_step_clock():
    k, n, every = 3, 40, 7
    a, b = periodic(3), periodic(3)
    a.substeps = k
    b.integrator.dt = a.dt / k
    seen = []
    a.attach(lambda s: seen.append((s.step_count, s.time)), every)
    a.run(n)
    b.run(k * n)
    assert np.array_equal(a.state.x, b.state.x) and np.array_equal(a.state.v, b.state.v)
    assert np.array_equal(a.bodies.pos, b.bodies.pos) and np.array_equal(a.bodies.omega, b.bodies.omega)
    assert a.step_count == n and a.time == pytest.approx(n * a.dt, rel=1e-14)
    assert a.dt == b.dt * k                                               # the step is given back
    assert [s for s, _ in seen] == list(range(every, n + 1, every))
    assert np.allclose([t for _, t in seen], np.arange(every, n + 1, every) * a.dt, rtol=1e-14)


def test_stability_asks_for_the_fewest_substeps_that_meet_the_target():
    sim = periodic(4)
    s1 = sim.stability()
    assert s1["substeps"] == 1 and s1["S"] <= STABILITY_TARGET and s1["gamma_dt"] == 0.0   # no damping in (14)
    for big in (30.0, 60.0, 120.0):
        dt = big * sim.dt
        s = sim.stability(dt)
        k = s["substeps"]
        assert s["S"] == pytest.approx(s["omega_dt"] ** 2, rel=1e-12)    # S = 2 gamma dt + (omega dt)^2
        assert k > 1 and sim.stability(dt / k)["S"] <= STABILITY_TARGET * (1 + 1e-12)
        assert sim.stability(dt / (k - 1))["S"] > STABILITY_TARGET
        assert s["S"] == pytest.approx(s1["S"] * big ** 2, rel=1e-9)     # no damping: S ~ dt^2


def test_more_than_max_substeps_is_refused_before_the_step():
    sim = periodic(5)
    dt = sim.dt
    k_needed = sim.stability(dt * 200.0)["substeps"]
    assert k_needed > MAX_SUBSTEPS
    sim.integrator.dt = dt * 200.0
    sim.stability_every = 1
    x0 = sim.state.x.copy()
    with pytest.raises(DivergenceError, match="sub-steps") as err:
        sim.step()
    assert err.value.step == 0 and len(err.value.particles) == 1 and "leap-frog bound" in err.value.hint
    assert np.array_equal(sim.state.x, x0) and sim.step_count == 0    # nothing was integrated


def test_a_divergence_mid_substep_restores_the_last_good_state_and_the_step():
    sim = periodic(6)
    sim.watch_every, sim.substeps = 5, 4
    sim.run(10)                                                  # a good state is kept at step 10
    x10, pos10 = sim.state.x.copy(), sim.bodies.pos.copy()
    sim.run(3)
    model, calls = sim.forces[0], {"n": 0}
    orig = model.add_forces

    def failing(*args):
        calls["n"] += 1
        if calls["n"] == 3:                                      # inside the second sub-step
            raise FloatingPointError("overflow")
        return orig(*args)
    model.add_forces = failing
    with pytest.raises(DivergenceError, match="NaN or inf") as err:
        sim.step()
    assert err.value.step == 14
    assert sim.dt == periodic(6).dt                              # the full step, not dt / 4
    assert sim.step_count == 10 and np.array_equal(sim.state.x, x10) and np.array_equal(sim.bodies.pos, pos10)


def test_restore_puts_the_snapshot_back_and_the_run_replays():
    """Exactly the saved state; the replay then agrees to round-off only (the neighbour list is
    rebuilt on restore, which changes the order of the pair sums)."""
    sim = periodic(7, body_force=1e-3)
    sim.run(20)
    snap = sim.snapshot()
    x20, omega20 = sim.state.x.copy(), sim.bodies.omega.copy()
    sim.run(30)
    x1, w1, t1 = sim.state.x.copy(), sim.bodies.omega.copy(), sim.time
    sim.restore(snap)
    assert sim.step_count == 20 and sim.time == snap["time"]
    assert np.array_equal(sim.state.x, x20) and np.array_equal(sim.bodies.omega, omega20)
    sim.run(30)
    assert sim.time == t1
    assert np.abs(sim.box.displacement(sim.state.x - x1)).max() < 1e-9 * sim.forces[0].a
    assert np.abs(sim.bodies.omega - w1).max() < 1e-9 * np.abs(w1).max()
