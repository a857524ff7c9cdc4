"""The verification kit: Hypothesis strategies and physics checks for any method's pieces.

A plugin author runs these against their own force model, integrator or thermostat::

    from refsim.testing import check_force_model
    check_force_model(MyForce.example())          # raises AssertionError on failure

and the project's own suite runs them over everything in the plugin registry
(``tests/test_kit.py``), so a newly registered model is tested without new test code.
Each check states its tolerance in its docstring.
"""
from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from .box import Box
from .simulation import LeapFrog, Simulation
from .state import FLUID, ParticleState

#: relative tolerance for quantities conserved to round-off (sums of O(N) pair terms)
ROUND_OFF = 1e-11


def typical_spacing(model) -> float:
    return float(getattr(model, "typical_spacing", model.cutoff / 2.5))


def lattice_state(model, n_side: int, rng: np.random.Generator, jitter: float = 0.15, kinds=None,
                  velocity: float = 0.05):
    """A jittered square lattice in a fully periodic box, at the model's typical spacing.

    Kinds are drawn from those the model acts between (``kinds`` overrides); velocities are
    random with scale ``velocity`` times the spacing per unit time.
    """
    a = typical_spacing(model)
    n_side = max(n_side, int(np.ceil(2.2 * model.cutoff / a)) + 1)
    L = n_side * a
    g = (np.arange(n_side) + 0.5) * a
    gx, gy = np.meshgrid(g, g)
    x = np.column_stack([gx.ravel(), gy.ravel()]) + rng.uniform(-jitter, jitter, (n_side ** 2, 2)) * a
    allowed = sorted({k for pair in model.kinds for k in pair}) if kinds is None else list(kinds)
    kind = rng.choice(allowed, size=len(x))
    m = float(getattr(model, "typical_mass", 1.0))
    v = rng.normal(scale=velocity * a, size=x.shape)
    box = Box(L, 0.0, L, periodic_y=True)
    box.wrap(x)
    state = ParticleState(x=x, v=v, m=m, kind=kind, fixed=np.zeros(len(x), bool))
    return state, box


def make_sim(model, state, box, dt=None, integrator=None, skin=None):
    dt = dt if dt is not None else float(getattr(model, "typical_dt", 0.002))
    integ = integrator if integrator is not None else LeapFrog(dt)
    skin = 0.3 * typical_spacing(model) if skin is None else skin
    sim = Simulation(state, box, [model], integ, skin=skin)
    sim.watch_every = 10**9
    return sim


def total_force(model, state, box) -> np.ndarray:
    sim = make_sim(model, state, box)
    sim.compute_forces()
    return state.f.copy()


def check_pair_antisymmetry(model, rng=None, trials: int = 20) -> None:
    """Two particles at random separations (0.8 a .. cutoff) and orientations: F_1 = -F_2 exactly
    (to 1e-13 of the force scale), and zero beyond the cut-off."""
    rng = rng or np.random.default_rng(0)
    a = typical_spacing(model)
    for _ in range(trials):
        ka, kb = model.kinds[rng.integers(len(model.kinds))]
        r = rng.uniform(0.8 * a, 1.2 * model.cutoff)
        phi = rng.uniform(0, 2 * np.pi)
        L = 10 * model.cutoff
        x = np.array([[L / 2, L / 2], [L / 2 + r * np.cos(phi), L / 2 + r * np.sin(phi)]])
        v = rng.normal(scale=0.05 * a, size=(2, 2))
        stt = ParticleState(x=x, v=v, m=float(getattr(model, "typical_mass", 1.0)), kind=[ka, kb],
                            fixed=np.zeros(2, bool))
        f = total_force(model, stt, Box(L, 0.0, L, periodic_y=True))
        scale = max(np.abs(f).max(), 1e-300)
        assert np.allclose(f[0], -f[1], rtol=0, atol=1e-13 * scale), (model.name, r, f)
        if r >= model.cutoff:
            assert np.all(f == 0.0), f"{model.name}: non-zero force {f} at r = {r} >= cutoff {model.cutoff}"


def check_total_force_zero(model, rng=None) -> None:
    """Many particles in a periodic box: the sum of all forces vanishes to ``ROUND_OFF`` relative
    to the sum of their magnitudes (Newton's third law, rule 2 of refsim.interfaces)."""
    rng = rng or np.random.default_rng(1)
    state, box = lattice_state(model, 10, rng)
    f = total_force(model, state, box)
    scale = np.abs(f).sum() + 1e-300
    assert np.abs(f.sum(axis=0)).max() <= ROUND_OFF * scale, (model.name, f.sum(axis=0), scale)


def check_momentum_conservation(model, integrator=None, steps: int = 100, rng=None) -> None:
    """Periodic box, no walls, no body force, no thermostat: total momentum after ``steps`` steps
    equals the initial one to ``ROUND_OFF`` times sum |m v| (plus the force-sum round-off)."""
    rng = rng or np.random.default_rng(2)
    state, box = lattice_state(model, 10, rng)
    sim = make_sim(model, state, box, integrator=integrator)
    p0 = sim.momentum()
    scale = float(np.sum(state.m[:, None] * np.abs(state.v))) + 1e-300
    sim.run(steps)
    assert np.all(np.isfinite(sim.state.x)), f"{model.name}: run became non-finite"
    dp = np.abs(sim.momentum() - p0).max()
    assert dp <= 100 * ROUND_OFF * scale, (model.name, dp, scale)


def check_rotational_invariance(model, rng=None) -> None:
    """Rotating an isolated cluster (no periodic images within reach) rotates its forces:
    ``F(R x) = R F(x)`` to 1e-10 relative."""
    rng = rng or np.random.default_rng(3)
    state, _ = lattice_state(model, 6, rng)
    L = 20 * state.x.max() + 10 * model.cutoff
    c = state.x.mean(axis=0)
    box = Box(L, -L / 2, L / 2, periodic_y=True)
    phi = rng.uniform(0, 2 * np.pi)
    R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    s0 = state.copy()
    s0.x = s0.x - c + L / 2 * np.array([1.0, 0.0])
    s1 = s0.copy()
    s1.x = (s0.x - [L / 2, 0.0]) @ R.T + [L / 2, 0.0]
    s1.v = s0.v @ R.T
    f0 = total_force(model, s0, box)
    f1 = total_force(model, s1, box)
    scale = np.abs(f0).max() + 1e-300
    assert np.allclose(f1, f0 @ R.T, rtol=0, atol=1e-10 * scale), model.name


def check_time_reversibility(integrator_cls=LeapFrog, model=None, steps: int = 200, rng=None) -> None:
    """Run forward, flip velocities, run back: positions return to 1e-8 of the spacing
    (round-off grows with the Lyapunov exponent, so ``steps`` stays modest).  Needs a
    conservative force model (not SPH viscosity, not a thermostat)."""
    from .forces import SplineForce
    rng = rng or np.random.default_rng(4)
    model = model or SplineForce.example()
    state, box = lattice_state(model, 8, rng, velocity=0.02)
    dt = float(getattr(model, "typical_dt", 0.002))
    sim = make_sim(model, state, box, integrator=integrator_cls(dt), skin=0.0)
    x0 = state.x.copy()
    sim.run(steps)
    sim.state.v *= -1
    sim.needs_forces = True
    sim.run(steps)
    d = box.displacement(sim.state.x - x0)
    assert np.abs(d).max() <= 1e-8 * typical_spacing(model), np.abs(d).max()


def check_thermostat(thermostat_cls, sim_factory, steps: int = 300, rtol: float = 0.05) -> None:
    """The thermostat's measured thermal kinetic energy over its ``target(sim)``, averaged step by
    step over the last third of ``steps`` steps, is 1 within ``rtol``."""
    sim = sim_factory()
    th = thermostat_cls.example(sim)
    sim.thermostat = th
    ratios = []
    for k in range(steps):
        sim.step()
        if k >= 2 * steps // 3:      # step by step: a stripe thermostat's particle set changes
            ratios.append(th.measure(sim) / th.target(sim))
    assert abs(np.mean(ratios) - 1.0) <= rtol, (thermostat_cls.name, np.mean(ratios))


def check_force_model(model) -> None:
    """All force-model checks of the kit (antisymmetry, Newton III, momentum, rotation)."""
    check_pair_antisymmetry(model)
    check_total_force_zero(model)
    check_momentum_conservation(model)
    check_rotational_invariance(model)


# ---------------------------------------------------------------------------- strategies
@st.composite
def periodic_boxes(draw, min_side=4.0, max_side=20.0):
    return Box(draw(st.floats(min_side, max_side)), 0.0, draw(st.floats(min_side, max_side)), periodic_y=True)


@st.composite
def configurations(draw, model=None, n_side=st.integers(6, 12)):
    """(state, box) pairs: a jittered lattice at the model's spacing, random kinds and velocities."""
    from .forces import SplineForce
    model = model or SplineForce.example()
    seed = draw(st.integers(0, 2**32 - 1))
    return lattice_state(model, draw(n_side), np.random.default_rng(seed),
                         jitter=draw(st.floats(0.0, 0.2)))


@st.composite
def scenes(draw, method="analytic", max_particles=2500):
    """Valid :class:`refsim.Scene` objects for ``method``."""
    from .scene import Scene
    return Scene(method=method, concentration=draw(st.floats(0.0, 0.3)),
                 n_particles=draw(st.integers(400, max_particles)), seed=draw(st.integers(0, 1000)))


__all__ = ["check_force_model", "check_pair_antisymmetry", "check_total_force_zero",
           "check_momentum_conservation", "check_rotational_invariance", "check_time_reversibility",
           "check_thermostat", "configurations", "periodic_boxes", "scenes", "lattice_state", "FLUID"]
