"""The verification kit: Hypothesis strategies and physics checks for any method's pieces.

Size: the verification kit, one short check per rule of :mod:`refsim.interfaces` and the Hypothesis
strategies they draw from; a plugin author reads it as one list.

A plugin author runs these against their own force model, integrator or thermostat::

    from refsim.testing import check_force_model
    check_force_model(MyForce.example())          # raises AssertionError on failure

and the project's own suite runs them over everything in the plugin registry
(``tests/test_kit.py``, ``tests/test_newcomer.py`` for methods), so a newly registered model is
tested without new test code.  Each check states its tolerance in its docstring; a failure is a
:class:`KitFailure` (an ``AssertionError``) naming the check, the quantity, the tolerance and the
likely fix.  :func:`check_method` runs the method-level checks on a :class:`~refsim.Method`.
"""
from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from .box import Box
from .simulation import LeapFrog, Simulation
from .state import FLUID, ParticleState

#: relative tolerance for quantities conserved to round-off (sums of O(N) pair terms)
ROUND_OFF = 1e-11


class KitFailure(AssertionError):
    """A check of the kit failed; the message names the check, the quantity, the tolerance and the
    likely fix."""


def _fail(check: str, who: str, what: str, fix: str) -> None:
    raise KitFailure(f"{check}({who}) failed: {what}.\n  likely fix: {fix}")


def _name(model) -> str:
    return getattr(model, "name", type(model).__name__)


def typical_spacing(model) -> float:
    return float(getattr(model, "typical_spacing", model.cutoff / 2.5))


def _typical(model) -> str:
    """The kit's typical state for ``model``, saying which values are defaults."""
    parts = []
    for attr, default in (("typical_spacing", f"cutoff / 2.5 = {model.cutoff / 2.5:.4g}"),
                          ("typical_mass", "1"), ("typical_dt", "0.002")):
        if hasattr(model, attr):
            parts.append(f"{attr} = {float(getattr(model, attr)):.4g}")
        else:
            parts.append(f"{attr} = {default} (default: the model does not set it)")
    return ", ".join(parts)


_ACCUMULATE = ("add each pair's force with refsim.forces.accumulate_component(state.f[:, d], i, j, w) "
               "(adds w to i and subtracts it from j), and compute it from the pair's own dx, dy, r and "
               "v_i - v_j only")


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
        if not np.allclose(f[0], -f[1], rtol=0, atol=1e-13 * scale):
            _fail("check_pair_antisymmetry", _name(model),
                  f"two particles (kinds {ka}, {kb}) at r = {r:.4g}: |F_1 + F_2| = "
                  f"{np.abs(f[0] + f[1]).max():.3g}, allowed 1e-13 x |F| = {1e-13 * scale:.3g}", _ACCUMULATE)
        if r >= model.cutoff and not np.all(f == 0.0):
            _fail("check_pair_antisymmetry", _name(model),
                  f"force {np.abs(f).max():.3g} at r = {r:.4g} >= cutoff {model.cutoff:.4g}, allowed exactly 0",
                  "the core passes pairs out to cutoff + skin: multiply the force by (r < cutoff), e.g. "
                  "w = np.where(r < self.cutoff, ..., 0.0), and keep `cutoff` the true range")


def check_total_force_zero(model, rng=None) -> None:
    """Many particles in a periodic box: the sum of all forces vanishes to ``ROUND_OFF`` relative
    to the sum of their magnitudes (Newton's third law, rule 2 of refsim.interfaces)."""
    rng = rng or np.random.default_rng(1)
    state, box = lattice_state(model, 10, rng)
    f = total_force(model, state, box)
    scale = np.abs(f).sum() + 1e-300
    total = np.abs(f.sum(axis=0)).max()
    if not total <= ROUND_OFF * scale:
        _fail("check_total_force_zero", _name(model),
              f"|sum of all forces| = {total:.3g} on a jittered periodic lattice of {state.n} particles, allowed "
              f"{ROUND_OFF:g} x sum |F| = {ROUND_OFF * scale:.3g} (Newton's third law)",
              _ACCUMULATE + "; a force on single particles (e.g. a wall potential) is not a pair force model")


def check_momentum_conservation(model, integrator=None, steps: int = 100, rng=None) -> None:
    """Periodic box, no walls, no body force, no thermostat: total momentum after ``steps`` steps
    equals the initial one to ``ROUND_OFF`` times sum |m v| (plus the force-sum round-off)."""
    rng = rng or np.random.default_rng(2)
    state, box = lattice_state(model, 10, rng)
    sim = make_sim(model, state, box, integrator=integrator)
    p0 = sim.momentum()
    scale = float(np.sum(state.m[:, None] * np.abs(state.v))) + 1e-300
    sim.compute_forces()
    a = typical_spacing(model)
    kick = float(np.abs(state.f).max() / np.min(state.m) * sim.dt ** 2 / a)   # first step's move, spacings
    with np.errstate(all="ignore"):
        sim.run(steps)
        dp = float(np.abs(sim.momentum() - p0).max())
    stiff = ("the kit's state may be far too dense or its step too long for this force: " + _typical(model)
             + f"; the first step moves the hardest-pushed particle by {kick:.3g} spacings (should be << 1). "
             "A short-range force (WCA, soft core, ...) needs `typical_spacing` set to its natural spacing "
             "(e.g. sigma for WCA), and `typical_mass`, `typical_dt` to a mass and a stable step")
    if not (np.all(np.isfinite(sim.state.x)) and np.isfinite(dp)):
        _fail("check_momentum_conservation", _name(model),
              f"positions became non-finite within {steps} leap-frog steps (dt = {sim.dt:.3g})", stiff)
    if not dp <= 100 * ROUND_OFF * scale:
        _fail("check_momentum_conservation", _name(model),
              f"|change of total momentum| after {steps} steps = {dp:.3g}, allowed 100 x {ROUND_OFF:g} x "
              f"sum |m v| = {100 * ROUND_OFF * scale:.3g}",
              (stiff + "; or: " + _ACCUMULATE) if kick > 0.1 else _ACCUMULATE)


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
    if not np.allclose(f1, f0 @ R.T, rtol=0, atol=1e-10 * scale):
        _fail("check_rotational_invariance", _name(model),
              f"cluster rotated by {np.degrees(phi):.1f} deg: max |F(R x) - R F(x)| = "
              f"{np.abs(f1 - f0 @ R.T).max():.3g}, allowed 1e-10 x max |F| = {1e-10 * scale:.3g}",
              "a pair force may depend on positions and velocities only through dx, dy, r and v_i - v_j "
              "(no fixed directions, no dependence on x or y themselves), and random numbers must not "
              "depend on the order of the pair list")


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
    d = float(np.abs(box.displacement(sim.state.x - x0)).max())
    if not d <= 1e-8 * typical_spacing(model):
        _fail("check_time_reversibility", getattr(integrator_cls, "name", integrator_cls.__name__),
              f"{steps} steps forward, velocities flipped, {steps} back: positions off by {d:.3g}, allowed "
              f"1e-8 x spacing = {1e-8 * typical_spacing(model):.3g}",
              "a time-symmetric scheme (kick-drift-kick leap-frog, refsim.LeapFrog) returns; an Euler step, "
              "random numbers or a force evaluated at the wrong half step do not")


def check_thermostat(thermostat_cls, sim_factory, steps: int = 300, rtol: float = 0.05) -> None:
    """The thermostat's measured thermal kinetic energy over its ``target(sim)``, averaged step by
    step over the last third of ``steps`` steps, is 1 within ``rtol``.

    ``sim_factory()`` returns a fresh :class:`~refsim.Simulation` (no thermostat yet) for the
    thermostat to act on, e.g. ``lambda: testing.make_sim(model, *testing.lattice_state(model, 12,
    rng, velocity=0.3))``; the kit puts ``thermostat_cls.example(sim)`` on it."""
    sim = sim_factory()
    th = thermostat_cls.example(sim)
    sim.thermostat = th
    ratios = []
    for k in range(steps):
        sim.step()
        if k >= 2 * steps // 3:      # step by step: a stripe thermostat's particle set changes
            ratios.append(th.measure(sim) / th.target(sim))
    mean = float(np.mean(ratios))
    if not abs(mean - 1.0) <= rtol:
        _fail("check_thermostat", getattr(thermostat_cls, "name", thermostat_cls.__name__),
              f"measure(sim) / target(sim) averaged over the last {len(ratios)} of {steps} steps = {mean:.4g}, "
              f"allowed 1 +- {rtol:g}",
              "measure and target must be the same quantity (both per particle, or both totals, of the "
              "particles the thermostat acts on); apply(sim) must rescale the thermal velocities toward "
              "target; sim_factory must give a system with particles where the thermostat acts")


def check_force_model(model) -> None:
    """All force-model checks of the kit (antisymmetry, Newton III, momentum, rotation)."""
    check_pair_antisymmetry(model)
    check_total_force_zero(model)
    check_momentum_conservation(model)
    check_rotational_invariance(model)


# ---------------------------------------------------------------------------- methods
def _method(method):
    from .interfaces import Method
    from .registry import get_method
    m = get_method(method) if not isinstance(method, Method) else method
    return m, getattr(m, "name", type(m).__name__)


def _closed_form(m) -> bool:
    return type(m).closed_form()


def method_scene(method, **fields):
    """A validated small scene for ``method`` (default N = 400, c = 0, seed 1, 20 steps), checked by
    the core and by ``method.validate`` (the method need not be registered)."""
    from .scene import Scene, validate
    m, name = _method(method)
    base = dict(method=name, n_particles=400, seed=1, steps=20)
    base.update(fields)
    sc = validate(Scene(**base))
    m.validate(sc)
    return sc


def check_method_validates(method, scene=None, bad=None) -> None:
    """``validate`` refuses what the method cannot run with a :class:`refsim.SceneError` naming a
    scene field: by default a time step 1000 times the method's own (capped at the core's limit 100);
    ``bad`` adds a list of field dicts, each of which must be refused."""
    from .scene import FIELD_NAMES, SceneError
    m, name = _method(method)
    sc = scene if scene is not None else method_scene(m)
    cases = list(bad or [])
    if not _closed_form(m):
        sim = m.build(sc, np.random.default_rng(sc.seed))
        cases.insert(0, {"dt": min(1000.0 * float(sim.dt), 100.0), "dt_factor": None})
    for fields in cases:
        try:
            bad_scene = sc.replace(**fields)
            from .scene import validate
            bad_scene = validate(bad_scene)
        except SceneError:
            continue                        # the core refuses it already
        try:
            m.validate(bad_scene)
        except SceneError as exc:
            if exc.field not in FIELD_NAMES:
                _fail("check_method_validates", name, f"validate refused {fields} with SceneError naming "
                      f"{exc.field!r}, which is not a scene field",
                      f"raise refsim.SceneError(field, value, allowed) with field one of {', '.join(FIELD_NAMES)}")
            continue
        except Exception as exc:  # noqa: BLE001
            _fail("check_method_validates", name, f"validate raised {type(exc).__name__}: {exc} for {fields}",
                  "raise refsim.SceneError(field, value, allowed): the CLI turns it into one line and exit 2")
        _fail("check_method_validates", name, f"validate accepted the scene with {fields}",
              "raise refsim.SceneError('dt', scene.dt, 'at most <the stability limit>') in validate for a "
              "time step the method cannot integrate (and for any other field it cannot run)")


def check_method_info(method, scene=None) -> None:
    """``build`` returns a :class:`~refsim.Simulation` that keeps the runner's contract
    (:func:`refsim.runner.build_checked`: a :class:`~refsim.RunInfo` in ``sim.info``, a finite ``speed_limit``), its
    mobile particles start inside ``y_bounds`` and no thermostat or body is left without particles."""
    from .runner import MethodContractError, build_checked
    from .simulation import Simulation
    m, name = _method(method)
    if _closed_form(m):
        return
    sc = scene if scene is not None else method_scene(m)
    try:
        sim = build_checked(m, sc, np.random.default_rng(sc.seed))
    except MethodContractError as exc:
        _fail("check_method_info", name, str(exc), f"give {exc.key!r} to the refsim.RunInfo of build "
              "(docs/plugins.md, section 3: the table of fields)")
    if not isinstance(sim, Simulation):
        _fail("check_method_info", name, f"build returned a {type(sim).__name__}",
              "return a refsim.Simulation (or override run() for a closed form)")
    lo, hi = sim.info.y_bounds
    y = sim.state.x[sim.state.mobile, 1]
    if len(y) and not ((y > lo) & (y < hi)).all():
        _fail("check_method_info", name, f"{int(np.count_nonzero((y <= lo) | (y >= hi)))} mobile particles start "
              f"outside y_bounds = ({lo:.4g}, {hi:.4g})",
              "y_bounds is the band the fluid and disks live in (refsim.channel.Channel.y_bounds): the "
              "divergence watch stops a run whose particle leaves it")


def check_method_reproducible(method, scene=None, steps: int = 20) -> None:
    """The same scene and seed give the same numbers, bit for bit: two builds run ``steps`` steps to
    identical positions and velocities (a closed-form method: two runs give the same result)."""
    m, name = _method(method)
    sc = scene if scene is not None else method_scene(m, steps=steps)
    fix = ("draw every random number from the rng passed to build (or from seeds drawn from it), never "
           "from numpy's global state, the clock or the order of a set")
    if _closed_form(m):
        from .runner import run_method
        a, b = run_method(m, sc), run_method(m, sc)
        da, db = a.to_dict(), b.to_dict()
        for d in (da, db):
            for k in ("wall_seconds", "cpu_seconds", "particle_steps_per_second"):
                d.pop(k, None)
        if da != db:
            keys = [k for k in da if da[k] != db.get(k)]
            _fail("check_method_reproducible", name, f"two runs of the same scene differ in {keys}", fix)
        return
    x = []
    for _ in range(2):
        sim = m.build(sc, np.random.default_rng(sc.seed))
        sim.run(steps)
        x.append((sim.state.x.copy(), sim.state.v.copy()))
    for k, what in ((0, "positions"), (1, "velocities")):
        if not np.array_equal(x[0][k], x[1][k]):
            d = float(np.nanmax(np.abs(x[0][k] - x[1][k])))
            _fail("check_method_reproducible", name, f"two builds of the same scene (seed {sc.seed}) differ "
                  f"after {steps} steps: max |difference of {what}| = {d:.3g}, allowed exactly 0", fix)


def check_method_watch(method, scene=None) -> None:
    """The divergence watch (:meth:`refsim.Simulation.watch`) of the built simulation sees a mobile
    particle put through a wall (beyond ``sim.info.y_bounds``), one faster than ``speed_limit``
    and a non-finite one; each raises :class:`refsim.DivergenceError` and puts the state back."""
    from .simulation import DivergenceError
    m, name = _method(method)
    if _closed_form(m):
        return
    sc = scene if scene is not None else method_scene(m)
    sim = m.build(sc, np.random.default_rng(sc.seed))
    sim.watch()                                   # the last good state
    x0, v0 = sim.state.x.copy(), sim.state.v.copy()
    st0 = sim.state
    mob = np.nonzero(st0.mobile)[0]
    i = int(mob[len(mob) // 2])
    # between the rows of the upper wall: past its inner row, where no fluid particle belongs
    wall_y = np.unique(st0.x[st0.fixed & (st0.x[:, 1] > np.median(st0.x[mob, 1])), 1].round(9))
    if len(wall_y) >= 2:
        y_wall = 0.5 * (wall_y[0] + wall_y[1])
    else:
        lo, hi = sim.y_bounds or (sim.box.y_lo, sim.box.y_hi)
        y_wall = (wall_y[0] if len(wall_y) else hi) + 0.1 * (hi - lo)

    def through_wall(st):
        st.x[i, 1] = y_wall

    def too_fast(st):
        st.v[i] = [2.0 * sim.speed_limit, 0.0]

    def not_finite(st):
        st.x[i, 0] = np.nan
    for what, spoil, fix in (
            ("a particle put through the upper wall", through_wall,
             "give Channel.y_bounds to the RunInfo as y_bounds (without it the watch uses the box, which the "
             "walls' own rows fill)"),
            ("a particle at twice speed_limit", too_fast, "set sim.speed_limit (e.g. 5 sound speeds) in build"),
            ("a non-finite position", not_finite, "keep Simulation.watch_every > 0 (default 10)")):
        spoil(sim.state)
        try:
            with np.errstate(all="ignore"):
                sim.watch()
        except DivergenceError:
            if not (np.array_equal(sim.state.x, x0) and np.array_equal(sim.state.v, v0)):
                _fail("check_method_watch", name, f"after {what} the watch raised but did not restore the "
                      "last good state", "do not override Simulation.watch/restore")
            continue
        _fail("check_method_watch", name, f"the divergence watch did not see {what}", fix)


def check_method(method, scene=None, steps: int = 20, bad=None) -> None:
    """All method-level checks: :func:`check_method_validates`, :func:`check_method_info`,
    :func:`check_method_reproducible`, :func:`check_method_watch` (a closed-form method, one that
    overrides ``run``: validation and reproducibility).  ``method`` is a name, a class or an
    instance; ``scene`` a small validated scene (default :func:`method_scene`)."""
    check_method_validates(method, scene, bad)
    check_method_info(method, scene)
    check_method_reproducible(method, scene, steps)
    check_method_watch(method, scene)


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
def scenes(draw, method=None, max_particles=2500):
    """Valid :class:`refsim.Scene` objects for ``method`` (None: the default method, :attr:`refsim.Scene.method`)."""
    from .scene import Scene
    return Scene(method=method, concentration=draw(st.floats(0.0, 0.3)),
                 n_particles=draw(st.integers(400, max_particles)), seed=draw(st.integers(0, 1000)))


__all__ = ["check_force_model", "check_pair_antisymmetry", "check_total_force_zero",
           "check_momentum_conservation", "check_rotational_invariance", "check_time_reversibility",
           "check_thermostat", "check_method", "check_method_validates", "check_method_info",
           "check_method_reproducible", "check_method_watch", "method_scene", "KitFailure",
           "configurations", "periodic_boxes", "scenes", "lattice_state", "FLUID"]
