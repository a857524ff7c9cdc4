"""The `pd` method (section 3.1): conservation laws, the force kernel, the stripe thermostat (16),
the channel flow at c = 0 and the multisphere proppant."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import refsim
from refsim.box import Box
from refsim.forces import spline_forces_plain
from refsim.registry import get_method, thermostats
from refsim.rigid import RigidBodies, disk_members
from refsim.scene import SceneError
from refsim.simulation import LeapFrog, Simulation
from refsim.state import FLUID, PROPPANT, ParticleState
from refsim.thermostat import StripeBerendsen, stream_velocity
from refsim_pd import params as P
from refsim_pd.method import build_periodic, pd_forces, thermal_velocities


def build(**kw):
    sc = refsim.make_scene(method="pd", **{"steps": 1, **kw})
    return get_method("pd").build(sc, np.random.default_rng(sc.seed))


def energy(sim):
    for fm in sim.forces:
        fm.compute_energy = True
    sim.compute_forces()
    for fm in sim.forces:
        fm.compute_energy = False
    return sim.kinetic_energy() + sim.potential_energy


def abs_momentum(sim):
    s = sim.state
    free = s.free
    tot = np.sum(s.m[free, None] * np.abs(s.v[free]))
    if sim.bodies is not None:
        tot += np.sum(sim.bodies.mass[:, None] * np.abs(sim.bodies.vel))
    return tot


def spin_bodies(sim, rng):
    """Give the bodies random translational and angular velocities (thermal-sized)."""
    b, p = sim.bodies, sim.info.parameters
    if b is None:
        return
    b.vel[:] = rng.normal(0, 0.3 * p["v0"], b.vel.shape)
    b.omega[:] = rng.normal(0, 0.3 * p["v0"] / b.radius)
    b.place(sim.state, sim.box)


# --------------------------------------------------------------------------- parameters
def test_parameters_at_reference_and_scaling():
    p = P.pd_parameters(40_000)
    assert (p.m, p.a, p.f) == (0.09, 0.3, 0.3)
    assert p.v_s == pytest.approx(2.449, abs=1e-3) and p.t_star == pytest.approx(0.7695, abs=1e-4)
    # default step: the measured leap-frog limit 0.0125 t*; the paper's 0.01 t* on request
    assert p.dt == pytest.approx(0.0125 * p.t_star) and p.g0 == pytest.approx(8.6e-5)
    assert P.pd_parameters(40_000, dt_factor=0.01).dt == pytest.approx(0.01 * p.t_star)
    assert p.kT == pytest.approx(1.5 * p.f * p.a / 12) and p.v0 == pytest.approx(0.14 * p.v_s)
    q = P.pd_parameters(2500)  # (21)-(28): N0/N = 16
    assert (q.a, q.m, q.f, q.g0) == pytest.approx((1.2, 1.44, 1.2, 16 * 8.6e-5))
    assert q.v_s == pytest.approx(p.v_s) and q.t_star == pytest.approx(4 * p.t_star)
    assert q.m / q.a0 ** 2 == pytest.approx(p.m / p.a0 ** 2) and 50 * q.a0 == pytest.approx(200 * p.a0)
    assert q.mu == pytest.approx(4 * P.MU_REF)
    # below N = 2500 the body force is held (a Newtonian fluid), above it follows (28)
    assert P.pd_parameters(1600).g0 == pytest.approx(q.g0) and P.pd_parameters(900).g0 == pytest.approx(q.g0)
    assert P.pd_parameters(10_000).g0 == pytest.approx(4 * 8.6e-5)


def test_build_info_and_body_force_renormalisation():
    sim = build(concentration=0.15, n_particles=2500, seed=2)
    info, p = sim.info, sim.info.parameters
    for key in ("channel_width", "channel_width_definition", "f_p", "density", "concentration", "n_proppant",
                "default_max_time", "min_time", "sample_every", "profile_every", "y_bounds", "overlap_tolerance"):
        assert getattr(info, key) is not None, key
    assert info.n_proppant == sim.bodies.n > 0 and abs(info.concentration - 0.15) < 0.02
    assert sim.body_force * info.density == pytest.approx(info.f_p)           # rho_s g = rho_f g0
    assert info.f_p == pytest.approx(p["rho_f"] * p["g0"])
    assert info.density > p["rho_f"] and sim.thermostat is not None
    assert info.min_time >= 3 * info.relaxation_time and sim.speed_limit == pytest.approx(5 * p["v_s"])
    assert build(n_particles=900).bodies is None                                  # c = 0: no rigid bodies
    assert build(n_particles=900, body_force=1e-3).body_force == 1e-3


def test_initial_state_profile_and_thermal_momentum():
    sim = build(n_particles=900, seed=3)
    s, p, w = sim.state, sim.info.parameters, sim.info.channel_width
    fl = s.kind == FLUID
    stream = p["v_max_init"] * (1 - (2 * s.x[fl, 1] / w - 1) ** 2)
    therm = s.v[fl] - np.column_stack([stream, 0 * stream])
    assert np.abs(therm.sum(axis=0)).max() < 1e-12 * np.abs(therm).sum()        # only the stream carries momentum
    assert p["v_max_init"] == pytest.approx(sim.info.f_p * w * w / (8 * p["mu"]))
    rest = build(n_particles=900, init="rest")
    assert np.abs(rest.momentum()).max() < 1e-12 * abs_momentum(rest)
    susp = build(n_particles=2500, concentration=0.2, init="suspension")
    assert susp.info.parameters["v_max_init"] == pytest.approx(
        P.pd_parameters(2500).g0 * susp.info.parameters["rho_f"] * w * w / (8 * P.mu_pd(2500))
        / refsim.theory.fit34(susp.info.concentration))


def test_thermal_velocities_have_speed_v0_and_no_momentum():
    v = thermal_velocities(1000, 0.3, np.random.default_rng(0))
    assert np.abs(v.sum(axis=0)).max() < 1e-12
    assert np.hypot(v[:, 0], v[:, 1]).mean() == pytest.approx(0.3, rel=0.01)


def test_validate_rejects_unstable_time_step_and_tiny_disks():
    m = get_method("pd")
    with pytest.raises(SceneError, match="dt_factor"):
        m.validate(refsim.Scene(method="pd", dt_factor=0.05))
    with pytest.raises(SceneError, match="dt"):
        m.validate(refsim.Scene(method="pd", n_particles=2500, dt=0.1))
    m.validate(refsim.Scene(method="pd", dt_factor=P.DT_MAX_OVER_TSTAR))
    with pytest.raises(SceneError, match="radius_ratio"):
        m.validate(refsim.Scene(method="pd", n_particles=400, concentration=0.1))
    m.validate(refsim.Scene(method="pd", n_particles=400, concentration=0.0))


# --------------------------------------------------------------------------- force kernel
@pytest.mark.parametrize("chunk", [32768, 37])
@pytest.mark.parametrize("periodic", [True, False])
def test_fast_force_equals_plain_loop(periodic, chunk, monkeypatch):
    # chunk = 37: the pair arithmetic in many cache blocks (refsim.forces.CHUNK) gives the same forces
    import refsim.forces
    monkeypatch.setattr(refsim.forces, "CHUNK", chunk)
    if periodic:
        sim = build_periodic(144, np.random.default_rng(4))
    else:
        sim = build(n_particles=144, seed=4)
    sim.run(30)   # leave the lattice: disordered, a few pairs across the periodic boundary
    sim.compute_forces()
    s, p = sim.state, sim.info.parameters
    ref = spline_forces_plain(s.x, p["a"], p["f"], p["a_cut"], sim.box) + s.m[:, None] * [sim.body_force, 0.0]
    mob = s.mobile  # wall-wall pairs are never listed: compare the particles that move
    err = np.abs(s.f[mob] - ref[mob]).max()
    assert err <= 1e-12 * np.abs(ref[mob]).max()


def test_contact_force_is_repulsive_and_vanishes_at_a():
    p = P.pd_parameters(2500)
    contact = pd_forces(p, with_proppant=True)[1]
    r = np.linspace(0.5, 2.0, 301) * p.a
    fm = contact.magnitude(r)
    assert np.all(fm[r < p.a] > 0) and np.all(fm[r >= p.a] == 0)
    assert contact.cutoff == p.a and set(contact.kinds) == {(PROPPANT, PROPPANT), (PROPPANT, 1)}


# --------------------------------------------------------------------------- conservation
@st.composite
def periodic_boxes(draw):
    n_side = draw(st.integers(12, 16))
    seed = draw(st.integers(0, 2**31))
    n_disks = draw(st.integers(0, 3))
    rng = np.random.default_rng(seed)
    w = n_side * P.pd_parameters(n_side ** 2).a0
    centres = [[w * (k + rng.uniform(0.2, 0.4)) / 3, rng.uniform(0, w)] for k in range(n_disks)]
    return n_side, seed, centres


@pytest.mark.property
@settings(max_examples=15)
@given(periodic_boxes())
def test_momentum_conserved_to_round_off(cfg):
    n_side, seed, centres = cfg
    rng = np.random.default_rng(seed)
    sim = build_periodic(n_side ** 2, rng, proppant=centres or None, radius_ratio=0.12)
    spin_bodies(sim, rng)
    P0, scale = sim.momentum(), abs_momentum(sim)
    sim.run(200)
    assert np.abs(sim.momentum() - P0).max() < 1e-12 * scale


def isolated_cluster(rng, with_disk=True):
    """A cold, rotating drop of PD fluid around one disk, far from the box edges."""
    p = P.pd_parameters(2500)
    L = 40 * p.a
    c = np.array([L / 2, L / 2])
    R = 2.5 * p.a
    g = np.arange(-6, 7) * p.a0
    pts = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    rr = np.hypot(*pts.T)
    pts = pts[(rr >= (R + 0.5 * p.a if with_disk else 0)) & (rr < 6 * p.a0)] + c
    nf = len(pts)
    v = thermal_velocities(nf, 0.3 * p.v0, rng)
    omega = 0.02 * p.v_s / p.a
    v += omega * np.column_stack([-(pts[:, 1] - c[1]), pts[:, 0] - c[0]])
    x, m, kind, body = [pts], [np.full(nf, p.m)], [np.full(nf, FLUID)], [np.full(nf, -1)]
    bodies = None
    if with_disk:
        offs = disk_members(R, p.a)
        k, mp = len(offs), 2 * p.m / p.a0 ** 2 * np.pi * R ** 2
        x.append(np.zeros((k, 2)))
        m.append(np.full(k, mp / k))
        kind.append(np.full(k, PROPPANT))
        body.append(np.zeros(k, int))
        bodies = RigidBodies(members=nf + np.arange(k), owner=np.zeros(k, int), offsets=offs, pos=c[None].copy(),
                             vel=np.array([[0.01, -0.02]]), angle=np.zeros(1), omega=np.array([0.5 * omega]),
                             mass=np.array([mp]), inertia=np.array([0.5 * mp * R * R]), radius=np.array([R]))
    xs = np.concatenate(x)
    state = ParticleState(x=xs, v=np.concatenate([v, np.zeros((len(xs) - nf, 2))]), m=np.concatenate(m),
                          kind=np.concatenate(kind), body=np.concatenate(body))
    box = Box(L, 0.0, L, periodic_y=True)
    if bodies is not None:
        bodies.place(state, box)
    sim = Simulation(state, box, pd_forces(p, with_disk, walls=False), LeapFrog(p.dt), bodies=bodies,
                     skin=p.skin)
    return sim, p


@pytest.mark.parametrize("with_disk", [False, True])
def test_angular_momentum_conserved_for_isolated_cluster(with_disk):
    sim, p = isolated_cluster(np.random.default_rng(5), with_disk)
    s = sim.state
    L0 = sim.angular_momentum()
    scale = np.sum(s.m * np.hypot(*s.x.T) * np.hypot(*s.v.T))
    sim.run(200)
    lo, hi = s.x.min(), s.x.max()
    assert 3 * p.a_cut < lo and hi < sim.box.lx - 3 * p.a_cut      # never interacted across the boundary
    assert abs(sim.angular_momentum() - L0) < 1e-12 * scale
    assert abs(L0) > 1e-3 * scale                                   # the test is not trivial


@pytest.mark.slow
@pytest.mark.parametrize("centres", [None, [[6.0, 10.0], [30.0, 40.0]]])
def test_energy_conserved_without_thermostat(centres):
    """Periodic box at about the operating temperature, 2000 steps of 0.01 t*.

    Measured (N = 400, T = 1.24-1.31 kT): max |E(t) - E(0)| / K = 1.8e-3 (1.9e-3 with two disks),
    the O(dt^2) fluctuation of velocity Verlet's shadow energy; linear drift over the 2000 steps
    -9e-5 K (-2e-5 K with disks).  (|E| is 0.4-0.45 K.)
    """
    rng = np.random.default_rng(6)
    sim = build_periodic(400, rng, proppant=centres, radius_ratio=0.15, v0=2 * P.pd_parameters(400).v0)
    spin_bodies(sim, rng)
    sim.run(200)                              # melt the lattice first
    E0, Es, Ks, ts = energy(sim), [], [], []
    for _ in range(100):
        sim.run(20)
        Es.append(energy(sim)), Ks.append(sim.kinetic_energy()), ts.append(sim.time)
    Es, K = np.asarray(Es), np.mean(Ks)
    slope = np.polyfit(np.asarray(ts) - ts[0], Es, 1)[0]
    assert np.max(np.abs(Es - E0)) < 4e-3 * K
    assert abs(slope * (ts[-1] - ts[0])) < 1e-3 * K


# --------------------------------------------------------------------------- thermostat
def test_thermostat_registered_and_example():
    assert thermostats()["berendsen-stripe"][0] is StripeBerendsen
    sim = build(n_particles=900)
    th = StripeBerendsen.example(sim)
    th.apply(sim)
    assert th.measure(sim) == pytest.approx(th.target(sim), rel=1e-12)
    assert th.thermal_energy(sim) == pytest.approx(th.k0(sim), rel=1e-12) and th.target(sim) == th.kT
    from refsim import testing                    # and on a generic periodic box of the kit
    from refsim.forces import SplineForce
    model = SplineForce.example()
    testing.check_thermostat(StripeBerendsen, lambda: testing.make_sim(
        model, *testing.lattice_state(model, 12, np.random.default_rng(0), velocity=0.3)))
    testing.check_thermostat(StripeBerendsen, lambda: build_periodic(400, np.random.default_rng(1)))


@pytest.mark.property
@settings(max_examples=25)
@given(st.integers(0, 2**31), st.sampled_from([None, 5.0, 50.0]), st.booleans())
def test_thermostat_reaches_target_and_keeps_layer_momenta(seed, tau_steps, dof):
    rng = np.random.default_rng(seed)
    sim = build(n_particles=900, seed=seed % 1000)
    s, p = sim.state, sim.info.parameters
    s.v[s.kind == FLUID] *= rng.uniform(0.3, 3.0)                   # too hot or too cold
    dt = sim.dt
    th = StripeBerendsen(p["kT"], p["stripe"], p["a_cut"], 0.0, sim.info.channel_width, dt=dt,
                         tau=None if tau_steps is None else tau_steps * dt, dof_correction=dof)
    sel = th._stripe(sim)
    k, u0 = stream_velocity(s.x[sel, 1], s.v[sel], s.m[sel], 0.0, p["a_cut"], th.n_layers)
    v_out = s.v[~np.isin(np.arange(s.n), sel)].copy()
    K_before, K0 = th.thermal_energy(sim), th.k0(sim)
    th.apply(sim)
    k, u1 = stream_velocity(s.x[sel, 1], s.v[sel], s.m[sel], 0.0, p["a_cut"], th.n_layers)
    assert np.abs(u1 - u0).max() < 1e-12 * np.abs(u0).max()           # layer momenta unchanged
    assert np.array_equal(s.v[~np.isin(np.arange(s.n), sel)], v_out)  # nothing outside the stripe
    Ka = th.thermal_energy(sim)
    c = 1.0 if tau_steps is None else 1.0 / tau_steps
    assert Ka == pytest.approx(K_before + c * (K0 - K_before), rel=1e-10)   # Berendsen: K -> K + dt/tau (K0 - K)


def fluid_temperature_profile(sim, n_layers=10, sub=5):
    """Thermal kinetic energy per fluid particle in ``n_layers`` layers across the channel
    (stream velocity from ``n_layers * sub`` finer layers so the shear does not count as heat)."""
    s, w = sim.state, sim.info.channel_width
    fl = s.kind == FLUID
    k, u = stream_velocity(s.x[fl, 1], s.v[fl], s.m[fl], 0.0, w / (n_layers * sub), n_layers * sub)
    dv = s.v[fl] - u[k]
    e = 0.5 * s.m[fl] * np.einsum("ij,ij->i", dv, dv)
    cnt = np.bincount(k, minlength=n_layers * sub)
    e = np.bincount(k, e, n_layers * sub) / np.maximum(cnt - 1, 1)   # one dof pair per layer mean
    return e.reshape(n_layers, sub).mean(axis=1)


@pytest.mark.slow
def test_thermostat_holds_temperature_in_sheared_channel():
    """N = 2500, c = 0, Poiseuille flow at the paper's Re: the stripe sits at K0 after every step; the
    viscous heat is carried to it by the flow.  Measured (steps 3000-7000): T(y)/kT = 1.29 at the
    walls to 1.10 at the centre, mean 1.19, at most 10 % from the mean.  The v0 start is at 0.6 kT;
    without the thermostat the fluid stays at 0.6-0.84 kT over this window (viscous heating alone
    adds ~0.4 % of kT per time unit), so the test fails if the stripe does not act."""
    sim = build(n_particles=2500, seed=7)
    p, th = sim.info.parameters, sim.thermostat
    sim.run(3000)                                                    # warm-up, ~ 0.3 relaxation times
    prof = []
    for _ in range(40):
        sim.run(100)
        assert th.thermal_energy(sim) == pytest.approx(th.k0(sim), rel=1e-10)
        prof.append(fluid_temperature_profile(sim) / p["kT"])
    T = np.mean(prof, axis=0)
    assert 1.05 < T.mean() < 1.35
    assert np.max(np.abs(T / T.mean() - 1)) < 0.15


# --------------------------------------------------------------------------- channel flow
@pytest.mark.slow
def test_proppant_never_crosses_wall_or_overlaps():
    """c = 0.3, N = 2500 (38 disks, R/a = 2.45), 4000 steps.  No member of a disk ever enters another
    disk's outer ring (the chord polygon of its members), no member reaches a wall row, and centre gaps
    stay above -OVERLAP_TOLERANCE a.  Measured: gaps reach -0.36 a (rings interlock and the fluid
    pressure presses them; members come to 0.88 a), members stay >= 1.2 a0 inside the channel."""
    from refsim_pd.method import OVERLAP_TOLERANCE
    sim = build(n_particles=2500, concentration=0.3, seed=8)
    b, p, w = sim.bodies, sim.info.parameters, sim.info.channel_width
    k_outer = int(round(2 * np.pi * (b.radius[0] - 0.5 * p["a"]) / p["a"]))
    ring = (b.radius[0] - 0.5 * p["a"]) * np.cos(np.pi / k_outer)     # inscribed radius of the outer ring
    seen = {"gap": np.inf, "inside": np.inf, "y": (np.inf, -np.inf)}

    def watch(sim):
        x = sim.state.x[b.members]
        d = x[:, None] - b.pos[None]                                  # member -> every body centre
        sim.box.displacement(d)
        r = np.hypot(d[..., 0], d[..., 1])
        r[np.arange(len(x)), b.owner] = np.inf
        seen["inside"] = min(seen["inside"], r.min() - ring)
        seen["gap"] = min(seen["gap"], b.min_gap(sim.box)[0])
        seen["y"] = (min(seen["y"][0], x[:, 1].min()), max(seen["y"][1], x[:, 1].max()))

    sim.attach(watch, 20)
    sim.run(4000)
    assert seen["inside"] > 0
    assert seen["gap"] > -OVERLAP_TOLERANCE * p["a"]
    assert seen["y"][0] > 0.25 * p["a0"] and seen["y"][1] < w - 0.25 * p["a0"]

def channel_viscosity(n, g, time, seeds):
    """mu of (12) (nominal width w = n a0) at c = 0: mean over seeds and its standard error.

    The error is the seed-to-seed scatter (or the mean blocking error if larger): independent runs
    of this fluid differ by 4-8 % in 1500 time units, three to four times the blocking error of one
    run, so one run's error bar is not to be trusted here.
    """
    runs = [refsim.run(method="pd", n_particles=n, seed=s, time=time, body_force=g) for s in seeds]
    mu = np.array([r.mu_eff for r in runs])
    err = max(mu.std(ddof=1) / math.sqrt(len(mu)), np.mean([r.mu_eff_stderr for r in runs]) / math.sqrt(len(mu)))
    return runs, mu.mean(), err


@pytest.mark.slow
def test_c0_profile_parabolic_and_viscosity_follows_25_at_equal_shear_rate():
    """(25), mu ~ f t*/a, is a statement about the fluid: tested at equal body force, i.e. equal
    dimensionless shear rate (wall rate x t* ~ 0.1) and equal heating per t* at both resolutions.
    (With the paper's body force (28) the shear rate x t* grows as N0/N, 0.34 at N = 900, and the
    fluid shear-thins: mu(900)/mu(1600) = 1.12-1.17 measured, see refsim_pd.params.MU_MEASURED.)

    Measured (seeds 1-3, 1000 time units each): mu(900) = 2.297, 2.240, 2.101, mean 2.213 +- 0.058;
    mu(1600) = 1.677, 1.634, 1.619, mean 1.643 +- 0.018; ratio 1.346 +- 0.038 against sqrt(1600/900)
    = 1.333.  Single profiles deviate from their best parabola by 0.9-3.2 % (mostly the noise of the
    time average); the seed-averaged profiles by about 1 %.
    """
    from refsim.analysis import fit_parabola
    g, seeds = 1.376e-3, (1, 2, 3)      # g: the paper's body force at N = 2500
    (runs1, mu1, e1), (runs2, mu2, e2) = (channel_viscosity(n, g, 1000, seeds) for n in (900, 1600))
    ratio, err = mu1 / mu2, mu1 / mu2 * math.hypot(e1 / mu1, e2 / mu2)
    assert abs(ratio - math.sqrt(1600 / 900)) < 3 * err, (ratio, err, mu1, e1, mu2, e2)
    assert err < 0.1 * ratio                                   # the test can fail
    for runs in (runs1, runs2):
        w = runs[0].channel_width
        y = np.asarray(runs[0].profile["y"]) - 0.5 * w
        fit = fit_parabola(y, np.mean([r.profile["v"] for r in runs], axis=0))
        assert fit.deviation < 0.02, fit.deviation
        assert abs(fit.width - w) < 0.05 * w


def test_disk_exclusion_removes_the_displaced_fluid_exactly():
    """The fluid removed for the disks is n_p pi R_ex^2 / a0^2 sites, R_ex = R - 0.12 a: a cut at R
    left the bulk of c = 0.15, N = 1600 1.4-2.1 % too dilute and mu_rel at 0.5-0.6 of Einstein's excess."""
    import math
    import refsim
    from refsim.registry import get_method
    from refsim_pd import method as M, params as PP
    for seed in (1, 2):
        sim = get_method("pd").build(refsim.make_scene(method="pd", n_particles=1600, concentration=0.15,
                                                       seed=seed), np.random.default_rng(seed))
        p = PP.pd_parameters(1600)
        info = sim.info.parameters
        r_ex = info["R"] - M.DISPLACED_GAP_OVER_A * p.a
        n_p = sim.info.n_proppant
        assert info["n_fluid"] == 1600 - round(n_p * math.pi * r_ex ** 2 / p.a0 ** 2)


@pytest.mark.slow
def test_relative_viscosity_at_c010_exceeds_one():
    """mu_rel(c = 0.1) > 1 by more than its error at N = 1600 (R/a = 1.96), eq. (1): 1 + 2c = 1.2.

    Two seeds each at c = 0 and 0.1, 3.2 relaxation times (18000 steps), mu from the mean COM velocity
    of the second half; the error is the seed scatter.  With the disks cut at R (bulk fluid 1-2 %
    too dilute) the measured mu_rel was 0.94-1.0 at c = 0.05."""
    mus = {}
    for c in (0.0, 0.1):
        vals = []
        for seed in (1, 2):
            sim = get_method("pd").build(refsim.make_scene(method="pd", n_particles=1600, concentration=c,
                                                           seed=seed), np.random.default_rng(seed))
            sim.run(9000)
            v = []
            for _ in range(90):
                sim.run(100)
                v.append(sim.com_velocity()[0])
            w, f_p = sim.info.channel_width, sim.info.f_p
            vals.append(f_p * w * w / (12 * np.mean(v)))
        mus[c] = np.array(vals)
    rel = mus[0.1].mean() / mus[0.0].mean()
    err = rel * math.hypot(mus[0.1].std(ddof=1) / mus[0.1].mean(), mus[0.0].std(ddof=1) / mus[0.0].mean()) / math.sqrt(2)
    err = max(err, 0.03 * rel)          # two seeds under-estimate the scatter: at least 3 %
    assert rel - 1.0 > 2 * err, (mus, rel, err)
