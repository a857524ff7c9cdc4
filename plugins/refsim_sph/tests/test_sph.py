"""The `sph` method (section 3.2): kernel (18), density (17), forces (17)-(20), walls, proppant
coupling, equilibration (section 4), time step, and the channel physics at c = 0.

Tolerances are stated in each test; the slow ones (marked) run the channel to steady state.
"""
import json
import time

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import quad

import refsim
from refsim import testing, theory
from refsim.channel import build_channel
from refsim.scene import Scene, SceneError, validate
from refsim.simulation import LeapFrog, Simulation
from refsim.state import FLUID, PROPPANT, WALL
from refsim_sph import equilibrate as eq
from refsim_sph import params as P
from refsim_sph.force import SPHForce, sph_forces_plain
from refsim_sph.kernel import (lattice_density, lattice_shear_factor, lucy, lucy_dpsi, lucy_dpsi_over_r,
                               lucy_with_gradient)
from refsim_sph.method import SPHMethod, make_forces


def scene(**kw):
    kw.setdefault("method", "sph")
    return validate(Scene(**kw))


def small_channel(n=144, c=0.1, seed=3, periodic=False, radius_ratio=0.2, jitter=0.1):
    """A small channel with proppant, jittered fluid, random fluid and body velocities."""
    rng = np.random.default_rng(seed)
    par = P.sph_parameters(n)
    ch = build_channel(n_particles=n, concentration=c, spacing=par.a, member_spacing=par.a, mass=par.m,
                       rng=rng, radius_ratio=radius_ratio, periodic_y=periodic)
    s = ch.state
    fl = s.kind == FLUID
    s.x[fl] += rng.uniform(-jitter, jitter, (fl.sum(), 2)) * par.a
    ch.box.wrap(s.x)
    s.v[fl] = rng.normal(0.0, 0.05, (fl.sum(), 2))
    if ch.bodies is not None:
        ch.bodies.vel[:] = rng.normal(0.0, 0.05, ch.bodies.vel.shape)
        ch.bodies.omega[:] = rng.normal(0.0, 0.02, ch.bodies.n)
        ch.bodies.place(s, ch.box)
    return ch, par


def sph_kwargs(par, **kw):
    d = dict(m=par.m, h=par.a_cut, rho0=0.99 * par.rho_nominal, B=par.B, nu=par.nu,
             eps_a2=par.eps_a2, f_core=par.f, a_core=par.a)
    d.update(kw)
    return d


# --------------------------------------------------------------------------- kernel (18)
@pytest.mark.parametrize("h", [0.3, 0.75, 2.5, 3.0])
def test_lucy_kernel_is_normalised_in_2d(h):
    # int psi d^2r = 2 pi int_0^h r psi(r) dr = 1 (quadrature, rtol 1e-12)
    val, _ = quad(lambda r: 2 * np.pi * r * lucy(r, h), 0, h, epsabs=0, epsrel=1e-13)
    assert val == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("h", [0.75, 2.5])
def test_lucy_gradient_matches_finite_difference(h):
    # central difference of psi, step 1e-5 h: truncation ~1e-10 relative, rtol 1e-7
    r = np.linspace(0.01, 0.99, 50) * h
    eps = 1e-5 * h
    fd = (lucy(r + eps, h) - lucy(r - eps, h)) / (2 * eps)
    np.testing.assert_allclose(lucy_dpsi(r, h), fd, rtol=1e-7, atol=1e-9 * lucy(0, h) / h)
    np.testing.assert_allclose(lucy_dpsi_over_r(r, h), lucy_dpsi(r, h) / r, rtol=1e-13)
    w, dwr = lucy_with_gradient(r, h)                     # the fused form of the hot path
    np.testing.assert_allclose(w, lucy(r, h), rtol=1e-13)
    np.testing.assert_allclose(dwr, lucy_dpsi_over_r(r, h), rtol=1e-13)


def test_lucy_kernel_vanishes_beyond_support_with_its_slope():
    h = 2.5
    r = np.array([h, 1.0001 * h, 2 * h, 10 * h])
    assert np.all(lucy(r, h) == 0) and np.all(lucy_dpsi(r, h) == 0) and np.all(lucy_dpsi_over_r(r, h) == 0)
    assert lucy_dpsi(0.0, h) == 0.0                       # smooth at the origin
    assert np.all(lucy_dpsi(np.linspace(1e-6, h * (1 - 1e-6), 100), h) < 0)


def test_lattice_sums_quoted_in_the_docs():
    # square-lattice density at h = 2.5 a0: 1 + 2.8e-4 (rows aligned), below 1 + 2.0e-3 sheared
    assert lattice_density(2.5) == pytest.approx(1.00028014, abs=1e-8)
    assert all(1.0002 < lattice_density(2.5, s) < 1.0021 for s in np.linspace(0, 1, 21))
    # shear factor of the discrete viscous term: 0.877 aligned, 0.969 half-shifted, mean 0.916
    assert lattice_shear_factor(2.5, 0.0) == pytest.approx(0.8773, abs=1e-4)
    assert lattice_shear_factor(2.5, 0.5) == pytest.approx(0.9691, abs=1e-4)
    mean = np.mean([lattice_shear_factor(2.5, s) for s in np.linspace(0, 1, 200, endpoint=False)])
    assert mean == pytest.approx(0.9163, abs=1e-4)


# --------------------------------------------------------------------------- density (17)
def test_uniform_lattice_density_equals_rho0_everywhere_including_next_to_walls():
    # The two wall rows continue the lattice and the kernel reaches 2.5 a0 < the 2 a0 + a0/2 the
    # rows cover, so every fluid particle, next to a wall too, has the lattice sum of the kernel:
    # rho / (m / a0^2) = 1 + 2.8e-4, identical to 1e-12.
    sim = SPHMethod().build(scene(n_particles=400, init="rest", steps=1), np.random.default_rng(0))
    sph = sim.forces[0]
    sim.compute_forces()
    fl = sim.state.kind == FLUID
    rho = sph.rho[fl] / sim.info.parameters["rho_nominal"]
    np.testing.assert_allclose(rho, lattice_density(2.5), rtol=1e-12)
    assert abs(rho.mean() - 1) < 5e-4
    # and rho0 was solved for the run's mean pressure p_run (0), the same rule as after equilibration
    K = sph.bulk_modulus()
    assert abs(sph.fluid_pressure(sim.state) - sim.info.parameters["p_run"]) < 1e-12 * K
    # wall pressure extrapolated from the fluid: the same pressure (uniform lattice)
    np.testing.assert_allclose(sph.p[sim.state.kind == WALL], sph.p[fl][0], rtol=0, atol=1e-12 * K)
    # at rest on the uniform lattice the SPH forces balance on every fluid particle: only the body
    # force m g remains (to 1e-12 of the pressure-force scale m p / (rho^2 a))
    par = sim.info.parameters
    scale = par["m"] * par["m"] * K / par["a"] ** 3
    f = sim.state.f[fl] - [par["m"] * sim.body_force, 0.0]
    assert np.abs(f).max() <= 1e-12 * scale


# --------------------------------------------------------------------------- fast == plain
OPTIONS = [dict(), dict(shear_correction=True), dict(members="boundary", shear_correction=True),
           dict(members="none"), dict(wall_pressure="rho0", wall_velocity="zero"),
           dict(wall_pressure="summed", members="boundary")]


@pytest.mark.parametrize("chunk", [32768, 41])
@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("opts", OPTIONS, ids=[",".join(f"{k}={v}" for k, v in o.items()) or "default"
                                              for o in OPTIONS])
def test_fast_sph_equals_the_plain_loops(opts, periodic, chunk, monkeypatch):
    # vectorized SPHForce == readable O(N^2) loops, forces and densities to 1e-12 relative, with the
    # pair arithmetic in one block and in many (refsim.forces.CHUNK = 41)
    import refsim.forces
    monkeypatch.setattr(refsim.forces, "CHUNK", chunk)
    ch, par = small_channel(periodic=periodic)
    s = ch.state
    kw = sph_kwargs(par, **opts)
    f = SPHForce(**kw)
    f.prepare(s, ch.box)
    f.bodies = ch.bodies
    omega = np.zeros(s.n)
    if ch.bodies is not None:
        omega[ch.bodies.members] = ch.bodies.omega[ch.bodies.owner]
    sim = Simulation(s, ch.box, [f], LeapFrog(0.01), bodies=ch.bodies, skin=0.3 * par.a)
    sim.compute_forces()
    F, rho, _p = sph_forces_plain(s.x, s.v, s.kind, ch.box, wall_self_density=f.wall_self_density,
                                  fixed=s.fixed, body=s.body, omega=omega, **kw)
    assert np.abs(s.f - F).max() <= 1e-12 * np.abs(F).max()
    sph_part = (s.kind == FLUID) | (s.kind == WALL)
    np.testing.assert_allclose(f.rho[sph_part], rho[sph_part], rtol=1e-12)


def test_sph_force_passes_the_verification_kit():
    # antisymmetry, Newton III, momentum, rotation invariance (tolerances in refsim.testing)
    testing.check_force_model(SPHForce.example())
    testing.check_force_model(SPHForce(m=1.0, h=2.5, rho0=1.0, B=6 / 7, nu=1.4, eps_a2=1e-3, f_core=1.0,
                                       a_core=1.0, members="density", wall_velocity="zero"))


def test_pair_forces_are_antisymmetric_pair_by_pair():
    # two particles of every kind pair, every option: F_1 = -F_2 to 1e-14 of the force scale
    rng = np.random.default_rng(5)
    box_L = 30.0
    from refsim.box import Box
    from refsim.state import ParticleState
    for opts in OPTIONS:
        for ka, kb in ((FLUID, FLUID), (FLUID, WALL), (FLUID, PROPPANT)):
            for _ in range(5):
                r = rng.uniform(0.5, 2.4)
                phi = rng.uniform(0, 2 * np.pi)
                x = np.array([[15, 15], [15 + r * np.cos(phi), 15 + r * np.sin(phi)]])
                s = ParticleState(x=x, v=rng.normal(0, 0.1, (2, 2)), m=1.0, kind=[ka, kb], fixed=[False, False])
                f = SPHForce(m=1.0, h=2.5, rho0=0.9, B=6 / 7, nu=1.4, eps_a2=1e-3, f_core=1.0, a_core=1.0,
                             **{k: v for k, v in opts.items() if k != "wall_pressure" or v != "summed"})
                sim = Simulation(s, Box(box_L, 0, box_L, periodic_y=True), [f], LeapFrog(0.01), skin=0.1)
                sim.compute_forces()
                scale = max(np.abs(s.f).max(), 1e-300)
                assert np.abs(s.f[0] + s.f[1]).max() <= 1e-14 * scale


# --------------------------------------------------------------------------- momentum
@pytest.mark.property
@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.sampled_from([100, 144, 196]), c=st.sampled_from([0.0, 0.08, 0.15]),
       jitter=st.floats(0.0, 0.2), shear=st.booleans())
def test_total_momentum_conserved_in_a_periodic_box(seed, n, c, jitter, shear):
    # Fully periodic box (no walls), no body force: SPH + core + spline contacts + rigid disks;
    # total momentum after 40 steps equals the initial one to 1e-12 of sum |m v| (round-off)
    ch, par = small_channel(n=n, c=c, seed=seed, periodic=True, radius_ratio=0.15, jitter=jitter)
    forces = make_forces(par, 0.99 * par.rho_nominal, ch.bodies is not None, bodies=ch.bodies,
                         members="boundary", shear_correction=shear)
    dt = 0.5 * min(P.dt_limits(par, proppant=True).values())
    sim = Simulation(ch.state, ch.box, forces, LeapFrog(dt), bodies=ch.bodies, skin=0.3 * par.a)
    sim.watch_every = 10**9
    # the jittered lattice can start a fluid particle deep in a member's contact (14): sub-step where
    # the local bound says so (found by Hypothesis: seed 2147483646, n 100, c 0.15, jitter 0.19 gave
    # omega dt = 7.5 at the start and NaN by step 17 without it); sub-steps conserve momentum too
    sim.stability_every = 1
    p0 = sim.momentum()
    scale = float(np.sum(ch.state.m[:, None] * np.abs(ch.state.v)))
    sim.run(40)
    assert np.all(np.isfinite(ch.state.x))
    assert np.abs(sim.momentum() - p0).max() <= 1e-12 * scale


# --------------------------------------------------------------------------- parameters, dt
def test_parameters_at_n0_and_their_scaling():
    p = P.sph_parameters(40000)
    assert p.a == pytest.approx(0.3) and p.m == pytest.approx(0.09) and p.rho_nominal == pytest.approx(1.0)
    assert p.a_cut == pytest.approx(0.75) and p.v_s == pytest.approx(2.4495, abs=1e-4)
    assert p.B == pytest.approx(6 / 7) and p.K == pytest.approx(6.0)
    assert p.nu == pytest.approx(0.42253, abs=1e-5) and p.g0 == pytest.approx(2e-4)
    assert p.t_star == pytest.approx(0.7695, abs=1e-4) and p.dt_paper == pytest.approx(0.01539, abs=1e-5)
    assert theory.reynolds(1.0, p.g0, 60.0, p.mu0) == pytest.approx(30.2, abs=0.1)     # (27)
    q = P.sph_parameters(10000)                                                              # (21), (22)
    assert q.a == pytest.approx(0.6) and q.m == pytest.approx(0.36) and q.f == pytest.approx(0.6)
    assert q.v_s == pytest.approx(p.v_s) and q.rho_nominal == pytest.approx(1.0)
    assert q.nu == p.nu and q.g0 == p.g0 and q.t_star == pytest.approx(2 * p.t_star)


def test_default_time_step_is_the_smallest_stability_limit():
    m = SPHMethod()
    for n in (2500, 40000):
        for c in (0.0, 0.15):
            sc = scene(n_particles=n, concentration=c)
            dt, lim = m.time_step(sc)
            assert dt == pytest.approx(m.SAFETY * min(lim.values()))
            assert ("contact" in lim) == (c > 0)
    # the paper's dt = 0.02 t* is allowed, about 2.3 times below the default at N = 2500
    sc = scene(n_particles=2500, dt_factor=0.02)
    dt, _ = m.time_step(sc)
    assert dt == pytest.approx(0.02 * P.sph_parameters(2500).t_star)


@pytest.mark.parametrize("field,value", [("dt", 1.0), ("dt_factor", 0.5)])
def test_time_step_above_the_limits_is_refused_with_the_limits(field, value):
    with pytest.raises(SceneError) as e:
        refsim.make_scene(method="sph", n_particles=2500, **{field: value})
    assert e.value.field == field and "sound" in str(e.value) and "viscous" in str(e.value)


def test_disk_too_small_and_mach_too_high_are_refused():
    with pytest.raises(SceneError) as e:
        refsim.make_scene(method="sph", n_particles=400, concentration=0.1)
    assert e.value.field == "n_particles"
    with pytest.raises(SceneError) as e:
        refsim.make_scene(method="sph", n_particles=400, body_force=0.5)
    assert e.value.field == "body_force"


# --------------------------------------------------------------------------- build / info
def test_c0_builds_only_what_it_needs_and_reports_info():
    sim = SPHMethod().build(scene(n_particles=400), np.random.default_rng(0))
    assert sim.bodies is None and len(sim.forces) == 1 and sim.thermostat is None
    info = sim.info
    for k in ("channel_width", "channel_width_definition", "f_p", "density", "concentration", "n_proppant",
              "default_max_time", "min_time", "sample_every", "profile_every", "y_bounds", "overlap_tolerance",
              "parameters"):
        assert getattr(info, k) is not None, k
    par = info.parameters
    assert not any(k.startswith("eq_") for k in par)           # no equilibration at c = 0
    assert info.min_time == pytest.approx(0.25 * par["viscous_time"])     # exact start at c = 0
    assert info.default_max_time == pytest.approx(info.min_time + 3 * par["viscous_time"])
    tau = par["viscous_time"]
    from refsim.theory import einstein, fit34
    # min_time = tau_s ln(A0 / (rtol / 4)): tau_s bounded by Einstein (1), A0 by fit (34) - 1 from (9)
    for kw, a0 in ((dict(init="rest"), 1.0), (dict(concentration=0.15), fit34(0.15) - 1),
                   (dict(concentration=0.15, init="suspension"), 0.15),
                   (dict(concentration=0.15, rtol=0.08), fit34(0.15) - 1)):
        sc = scene(n_particles=400, **kw)
        tau_s = tau / einstein(kw.get("concentration", 0.0))   # the suspension's viscous time (upper bound)
        t_min, t_max = SPHMethod.run_times(sc, tau, "concentration" in kw)
        assert t_min == pytest.approx(tau_s * np.log(a0 / (0.25 * sc.rtol)), rel=1e-12)
        assert t_max == pytest.approx(t_min + 3 * tau_s)
    assert np.isfinite(sim.speed_limit)
    json.dumps(par)                                             # result.json must hold it


@pytest.fixture
def short_equilibration(tmp_cache, monkeypatch):
    """A shortened schedule (4 + 10 + 4 crossing times) for tests about other things."""
    monkeypatch.setattr(eq, "COMPRESS", 4.0)
    monkeypatch.setattr(eq, "RAMP", 10.0)
    monkeypatch.setattr(eq, "HOLD", 4.0)
    return tmp_cache


@pytest.mark.parametrize("init", ["poiseuille", "suspension", "rest"])
def test_start_profiles(init, short_equilibration):
    c = 0.1
    sim = SPHMethod().build(scene(n_particles=1600, concentration=c, init=init, seed=2), np.random.default_rng(2))
    par, w = sim.info.parameters, sim.info.channel_width
    vm0 = par["g0"] * w * w / (8 * par["nu"])
    expect = {"poiseuille": vm0, "suspension": vm0 / theory.fit34(c), "rest": 0.0}[init]
    assert par["v_max_start"] == pytest.approx(expect)
    s = sim.state
    fl = s.kind == FLUID
    y = s.x[fl, 1]
    np.testing.assert_allclose(s.v[fl, 0], expect * (1 - (2 * y / w - 1) ** 2), rtol=1e-12, atol=1e-15)
    assert np.all(s.v[s.kind == WALL] == 0)
    b = sim.bodies
    np.testing.assert_allclose(b.vel[:, 0], expect * (1 - (2 * b.pos[:, 1] / w - 1) ** 2), rtol=1e-12, atol=1e-15)


def test_density_check_flags_a_void():
    ch, par = small_channel(n=144, c=0.0, jitter=0.0)
    f = SPHForce(**sph_kwargs(par))
    sim = Simulation(ch.state, ch.box, [f], LeapFrog(0.01), skin=0.3 * par.a)
    sim.compute_forces()
    assert f.check(ch.state) is None
    f.rho0 = 3.0 * f.rho0             # every fluid particle now at rho/rho0 ~ 0.33
    assert "outside [0.5, 1.5]" in f.check(ch.state)


def test_profile_snapshots_work_with_sph(tmp_path):
    res = refsim.run(method="sph", n_particles=400, steps=20, profile_every=5, out=tmp_path / "r")
    assert [s["time"] for s in res.snapshots] == pytest.approx([5 * k * res.dt for k in (1, 2, 3, 4)])
    assert all(len(s["v"]) == 20 for s in res.snapshots)
    assert json.loads((tmp_path / "r" / "result.json").read_text())["snapshots"]


# --------------------------------------------------------------------------- equilibration
@pytest.mark.slow
def test_equilibration_fills_the_voids_at_the_target_pressure(tmp_cache):
    # N = 1600 (R/a = 2), c = 0.15.  After the procedure of section 4: mean fluid pressure
    # = 0.01 K (to 1e-9: rho0 is solved for it); the density field uniform: measured rho/rho0 in
    # [1.0034, 1.0148], std 0.08 % (a uniform fluid at 0.01 K has rho/rho0 = 1.0097), asserted
    # all within 2 % of 1.0097 and std < 0.5 %; the largest empty circle between particles
    # (disk interiors excluded) measured 1.01 a before and 0.80 a after (a square lattice has
    # 0.707 a), asserted < 0.9 a; disks may interlock their member rings (measured -0.25 a)
    # but by less than the overlap tolerance 0.5 a.
    from scipy.spatial import cKDTree
    sc = scene(n_particles=1600, concentration=0.15, seed=4)
    par = P.sph_parameters(1600)
    ch = build_channel(n_particles=1600, concentration=0.15, spacing=par.a, member_spacing=par.a,
                       mass=par.m, rng=np.random.default_rng(4))
    forces = make_forces(par, par.rho_nominal, True, bodies=ch.bodies, **SPHMethod.sph_options)

    def largest_void():
        a, w = par.a, ch.w
        g = np.arange(0, w, a / 4) + a / 8
        X, Y = np.meshgrid(g, g)
        pts = np.column_stack([X.ravel(), Y.ravel()])
        d = pts[:, None] - ch.bodies.pos[None]
        d[..., 0] -= w * np.rint(d[..., 0] / w)
        pts = pts[~(np.hypot(d[..., 0], d[..., 1]) < ch.radius).any(1)]
        x = ch.state.x.copy()
        x[:, 0] %= w
        dist, _ = cKDTree(x + [0, 10], boxsize=[w, 1e6]).query(pts + [0, 10])
        return dist.max() / a

    before = largest_void()
    info = eq.equilibrated(ch, forces, par, sc, dt_max=min(P.dt_limits(par).values()),
                           sph_options=SPHMethod.sph_options)
    sph = forces[0]
    assert info["eq_pressure"] == pytest.approx(0.01 * sph.bulk_modulus(), rel=1e-9)
    rr = sph.rho[ch.state.kind == FLUID] / sph.rho0
    assert np.all(np.abs(rr - 1.07 ** (1 / 7)) < 0.02) and rr.std() < 0.005
    after = largest_void()
    assert after < before and after < 0.9
    assert ch.bodies.min_gap(ch.box)[0] > -0.5 * par.a
    assert np.all(ch.state.v == 0)


def test_equilibration_is_cached_atomically_and_keyed(short_equilibration, monkeypatch):
    tmp_cache = short_equilibration
    calls = []
    real = eq.equilibrate

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(eq, "equilibrate", counting)
    sc = scene(n_particles=1600, concentration=0.1, seed=7, steps=1)
    s1 = SPHMethod().build(sc, np.random.default_rng(7))
    s2 = SPHMethod().build(sc, np.random.default_rng(7))
    assert len(calls) == 1
    assert s2.info.parameters["eq_from_cache"] and not s1.info.parameters["eq_from_cache"]
    np.testing.assert_array_equal(s1.state.x, s2.state.x)
    np.testing.assert_array_equal(s1.state.v, s2.state.v)           # same rng stream either way
    assert s1.forces[0].rho0 == s2.forces[0].rho0
    files = list((tmp_cache / "sph").iterdir())
    assert len(files) == 1 and files[0].suffix == ".npz"             # no temporary files left
    SPHMethod().build(sc.replace(seed=8), np.random.default_rng(8))  # another seed: another entry
    assert len(calls) == 2 and len(list((tmp_cache / "sph").iterdir())) == 2
    monkeypatch.setenv("REFSIM_CACHE", "off")
    SPHMethod().build(sc, np.random.default_rng(7))
    assert len(calls) == 3


# --------------------------------------------------------------------------- channel physics
def _layer_exact(w, nl, vm):
    e = np.linspace(0, w, nl + 1)
    lo, hi = 2 * e[:-1] / w - 1, 2 * e[1:] / w - 1
    return vm * (1 - (hi ** 3 - lo ** 3) / (3 * (hi - lo)))


@pytest.mark.slow
def test_c0_steady_profile_is_poiseuille_with_the_prescribed_viscosity():
    # N = 900 (30 particles across), from the exact profile, 1.5 viscous times, profile averaged
    # over the detected steady part.  Measured: RMS error of the layer profile 0.07 % of v_max
    # (max 0.08 %), mu_eff (12) with w = n a0 0.10 % below nu rho_f, zeros of the fitted
    # parabola 0.007 a0 inside the planes y = 0, w (N = 2500: 0.02 %, 0.02 %, 0.007 a0).
    # Asserted: RMS < 0.3 %, max < 0.5 %, |mu_eff / mu0 - 1| < 0.5 %, zeros within 0.05 a0.
    # (Walls with zero velocity fail it by 4.6 %, the uncorrected viscous term by 6 %, a
    # background pressure of 0.01 K by 1.8 % on the centre line.)
    from refsim import analysis
    res = refsim.run(method="sph", n_particles=900, time=1300.0, n_layers=15)
    par, w = res.parameters, res.channel_width
    y, v = np.array(res.profile["y"]), np.array(res.profile["v"])
    vm = par["g0"] * w * w / (8 * par["nu"])
    vex = _layer_exact(w, len(y), vm)
    assert np.sqrt(np.mean((v - vex) ** 2)) < 0.003 * vm
    assert np.abs(v - vex).max() < 0.005 * vm
    assert res.mu_eff == pytest.approx(par["mu0"], rel=0.005)
    fit = analysis.fit_parabola(y - w / 2, v)
    assert abs(fit.zeros[0] + w / 2) < 0.05 * par["a"] and abs(fit.zeros[1] - w / 2) < 0.05 * par["a"]
    assert res.hydrodynamic_width == pytest.approx(w, abs=0.1 * par["a"])


@pytest.mark.slow
def test_startup_from_rest_follows_the_series_solution():
    # From rest at c = 0 the profile follows the start-up series (theory.startup_profile).
    # N = 400 (20 across), 10 layers, snapshots every 2 % of the viscous time up to one viscous
    # time: RMS error over layers and snapshots < 0.5 % of the steady v_max (measured 0.17 % in
    # 1.0 CPU s; N = 900: 0.10 % in 2.8 s; at a background pressure of 0.01 K it is 1.6 %).
    # Timings are printed, not asserted.
    t0 = time.process_time()
    sc = scene(n_particles=400, init="rest", n_layers=10)
    sim = SPHMethod().build(sc, np.random.default_rng(0))
    par, w = sim.info.parameters, sim.info.channel_width
    tau = par["viscous_time"]
    from refsim.observers import VelocityProfile
    prof = VelocityProfile(w, 10)
    every = max(1, int(0.02 * tau / sim.dt))
    sim.attach(prof.snapshot, every)
    sim.run(int(tau / sim.dt))
    cpu = time.process_time() - t0
    vm = par["g0"] * w * w / (8 * par["nu"])
    errs = []
    for snap in prof.snapshots:
        y = np.array(snap["y"]) - w / 2
        ex = np.array([quad(lambda s: theory.startup_profile(s, snap["time"], w, par["g0"], par["nu"]),
                            yy - w / 20, yy + w / 20)[0] / (w / 10) for yy in y])
        errs.append(np.array(snap["v"]) - ex)
    rms = np.sqrt(np.mean(np.square(errs))) / vm
    print(f"start-up: RMS error {rms:.4f} v_max after {cpu:.1f} CPU s")
    assert rms < 0.005


@pytest.mark.parametrize("opts", [dict(), dict(members="boundary", shear_correction=True)])
def test_forces_do_not_depend_on_the_pair_order(opts):
    """The force pass takes views when the pairs come grouped by kind (fluid-fluid first, as the
    neighbour list builds them) and index sets otherwise: a shuffled pair list, where the
    fluid-fluid pairs (and their core term (20)) are no prefix, gives the same forces."""
    from refsim.pairs import Pairs
    ch, par = small_channel()
    s = ch.state
    f = SPHForce(**sph_kwargs(par, **opts))
    f.bodies = ch.bodies
    sim = Simulation(s, ch.box, [f], LeapFrog(0.01), bodies=ch.bodies, skin=0.3 * par.a)
    sim.compute_forces()
    ref, pe_ref = s.f.copy(), sim.potential_energy
    built = sim.nlist.pairs
    perm = np.random.default_rng(1).permutation(len(built))
    shuffled = Pairs(built.i[perm], built.j[perm])
    shuffled.update(s.x, ch.box)
    sel = shuffled.select(0, s.kind, f.kinds)
    assert not isinstance(sel, slice)
    s.f.fill(0.0)
    pe = f.add_forces(s, shuffled, sel)
    assert np.abs(s.f - ref).max() <= 1e-12 * np.abs(ref).max()
    assert pe == pytest.approx(pe_ref, rel=1e-12) and pe_ref > 0


def test_a_rebuild_frees_the_old_pair_list_and_its_caches_first(monkeypatch, tmp_path):
    """Memory at large N (1.6e5 with proppant: peak 566 -> 376 MB): the SPH force's per-list
    arrays live on the pair list, so when the neighbour list drops the old list before finding the
    new pairs, nothing else keeps the old arrays (and their incidence products) alive."""
    import gc
    import weakref

    from refsim import pairs as pairs_mod
    from refsim.registry import get_method
    monkeypatch.setenv("REFSIM_CACHE", str(tmp_path / "cache"))
    sc = refsim.make_scene(method="sph", n_particles=900, concentration=0.15, seed=1)
    sim = get_method("sph").build(sc, np.random.default_rng(1))
    sim.run(10)
    old = weakref.ref(sim.nlist.pairs)
    assert "_caches" in sim.nlist.pairs.__dict__ and "_sums" in sim.nlist.pairs.__dict__
    seen = []
    finder = pairs_mod.FINDERS[sim.nlist.finder]

    def watching(*a, **k):
        seen.append(old() is None)
        return finder(*a, **k)
    monkeypatch.setitem(pairs_mod.FINDERS, sim.nlist.finder, watching)
    gc.disable()                    # freed by reference counting, not by a later collection
    try:
        sim.nlist.build(sim.state, sim.box)
    finally:
        gc.enable()
    assert seen == [True]
