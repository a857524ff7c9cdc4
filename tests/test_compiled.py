"""The compiled pair kernels (numba, the ``fast`` extra) against the NumPy ones, which are the reference
(:mod:`refsim.kernels`): forces, densities, boundary values and disk torques to 1e-12 relative (max norm)
on Hypothesis-generated configurations, and whole 200-step runs to 1e-9 in every observable of
``result.json``.  The twins are written to do the same floating-point operations in the same order, so on
the machines measured they agree to the bit; the tests ask only what the issue promises.

Skipped as a whole when numba does not import (the NumPy-only install); the kernel option's behaviour
without numba is tested at the end with numba hidden.
"""
import json
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import refsim
from refsim import kernels
from refsim.box import Box
from refsim.channel import build_channel
from refsim.forces import SplineForce
from refsim.simulation import LeapFrog, Simulation
from refsim.state import FLUID, PROPPANT, WALL, ParticleState

RTOL = 1e-12


def _numba():
    return pytest.importorskip("numba")


def evaluate(sim, kernel):
    """Forces, SPH densities and pressures, and the disks' force and torque (eq. 15) with ``kernel``."""
    kernels.apply(sim, kernel)             # the force models and the per-step pair geometry
    sim.nlist.pairs = None                 # the same pair list, rebuilt: nothing left from the other kernel
    sim.compute_forces()
    p = sim.nlist.pairs
    out = {"f": sim.state.f.copy(), "dx": p.dx.copy(), "dy": p.dy.copy(), "r2": p.r2.copy(),
           "i": p.i.copy(), "j": p.j.copy()}     # the grouped pair list: the same pairs in the same order
    if p.category_starts is not None:
        out["category_starts"] = np.asarray(p.category_starts).copy()
    for k, fm in enumerate(sim.forces):
        if getattr(fm, "rho", None) is not None:
            sph = (sim.state.kind == FLUID) | (sim.state.kind == WALL) | (
                (sim.state.kind == PROPPANT) & (fm.members == "boundary"))
            out[f"rho{k}"] = fm.rho[sph].copy()
            out[f"p{k}"] = fm.p[sph].copy()
            if fm.lam is not None and fm.shear_correction:
                out[f"lam{k}"] = fm.lam.copy()
    if sim.bodies is not None and sim.bodies.n:
        F, T = sim.bodies.force_torque(sim.state.f)
        out["body_force"], out["torque"] = F, T
    return out


def assert_twins(sim):
    """NumPy and compiled kernels on the same configuration: every quantity to RTOL of its max norm."""
    _numba()
    a = evaluate(sim, "numpy")
    b = evaluate(sim, "compiled")
    assert set(a) == set(b)
    for k in a:
        scale = float(np.abs(a[k]).max()) if a[k].size else 0.0
        err = float(np.abs(b[k] - a[k]).max()) if a[k].size else 0.0
        assert np.all(np.isfinite(b[k])) == np.all(np.isfinite(a[k])), k
        assert err <= RTOL * scale, f"{k}: |compiled - numpy| = {err:.3g}, max |numpy| = {scale:.3g}"
    kernels.apply(sim, "numpy")
    return a


# --------------------------------------------------------------------------- configurations
def pd_channel(n, c, seed, periodic, jitter, proppant=None):
    from refsim_pd import params as PP
    from refsim_pd.method import pd_forces
    rng = np.random.default_rng(seed)
    p = PP.pd_parameters(n)
    ch = build_channel(n_particles=p.n, concentration=c, spacing=p.a0, member_spacing=p.a, mass=p.m, rng=rng,
                       radius_ratio=0.15, periodic_y=periodic, proppant=proppant)
    s = ch.state
    fl = s.kind == FLUID
    s.x[fl] += rng.uniform(-jitter, jitter, (fl.sum(), 2)) * p.a
    ch.box.wrap(s.x)
    s.v[fl] = rng.normal(0.0, 0.1, (fl.sum(), 2))
    if ch.bodies is not None:
        ch.bodies.omega[:] = rng.normal(0.0, 0.02, ch.bodies.n)
        ch.bodies.place(s, ch.box)
    forces = pd_forces(p, ch.bodies is not None, walls=not periodic)
    return Simulation(s, ch.box, forces, LeapFrog(0.01), bodies=ch.bodies, skin=p.skin)


def sph_channel(n, c, seed, periodic, jitter, opts, proppant=None):
    from refsim_sph import params as P
    from refsim_sph.method import make_forces
    rng = np.random.default_rng(seed)
    par = P.sph_parameters(n)
    ch = build_channel(n_particles=n, concentration=c, spacing=par.a, member_spacing=par.a, mass=par.m,
                       rng=rng, radius_ratio=0.15, periodic_y=periodic, proppant=proppant)
    s = ch.state
    fl = s.kind == FLUID
    s.x[fl] += rng.uniform(-jitter, jitter, (fl.sum(), 2)) * par.a
    ch.box.wrap(s.x)
    s.v[fl] = rng.normal(0.0, 0.05, (fl.sum(), 2))
    if ch.bodies is not None:
        ch.bodies.vel[:] = rng.normal(0.0, 0.05, ch.bodies.vel.shape)
        ch.bodies.omega[:] = rng.normal(0.0, 0.02, ch.bodies.n)
        ch.bodies.place(s, ch.box)
    opts = dict(opts)
    power = opts.pop("power_law", False)
    forces = make_forces(par, 0.99 * par.rho_nominal, ch.bodies is not None, bodies=ch.bodies, **opts)
    if power:
        forces[0].power_law = {"n": 0.6, "M": par.nu, "gamma_0": 1e-3, "mu_max": 10 * par.nu}
    forces[0].prepare(s, ch.box)
    return Simulation(s, ch.box, forces, LeapFrog(0.01), bodies=ch.bodies, skin=0.3 * par.a)


SPH_OPTIONS = [dict(members="boundary", shear_correction=True), dict(members="boundary"),
               dict(members="density"), dict(members="none"),
               dict(wall_pressure="rho0", wall_velocity="zero", members="boundary"),
               dict(wall_pressure="summed", members="boundary"),
               dict(members="boundary", shear_correction=True, power_law=True)]


@pytest.mark.property
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.sampled_from([100, 144]), c=st.sampled_from([0.0, 0.1, 0.2]),
       periodic=st.booleans(), jitter=st.floats(0.0, 0.25), opts=st.sampled_from(SPH_OPTIONS))
def test_sph_compiled_equals_numpy_on_channels(seed, n, c, periodic, jitter, opts):
    """Walls (or a periodic wrap in y), disks of members, every boundary option, the shear factors and
    the power-law carrier: forces, densities, pressures, shear factors, disk forces and torques."""
    assert_twins(sph_channel(n, c, seed, periodic, jitter, opts))


@pytest.mark.property
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.sampled_from([100, 196]), c=st.sampled_from([0.0, 0.1, 0.2]),
       periodic=st.booleans(), jitter=st.floats(0.0, 0.2))
def test_pd_compiled_equals_numpy_on_channels(seed, n, c, periodic, jitter):
    """The spline force (14) at a_cut = 2.1 a (fluid, wall, fluid-member pairs) and its purely repulsive
    contact (member-member, member-wall), with the disks' forces and torques."""
    assert_twins(pd_channel(n, c, seed, periodic, jitter))


@pytest.mark.parametrize("method", ["pd", "sph"])
@pytest.mark.parametrize("wall", ["bottom", "top"])
def test_a_disk_touching_a_wall(method, wall):
    """A disk whose members touch a wall row: the member-wall contact and (SPH) the member
    boundary particles beside the wall's."""
    if method == "pd":
        from refsim_pd import params as PP
        spacing = PP.pd_parameters(196).a0
    else:
        from refsim_sph import params as P
        spacing = P.sph_parameters(196).a
    w = 14 * spacing                  # the channel width of N = 196 (build_channel: sqrt(N) lattice rows)
    R = 0.15 * w
    y = R if wall == "bottom" else w - R
    make = pd_channel if method == "pd" else (lambda *a, proppant: sph_channel(*a, dict(members="boundary"),
                                                                              proppant=proppant))
    sim = make(196, 0.0, 1, False, 0.05, proppant=[[0.5 * w, y]])
    assert sim.bodies is not None and sim.bodies.n == 1
    out = assert_twins(sim)
    assert abs(out["body_force"][0, 1]) > 0         # the wall pushes


@st.composite
def loose_particles(draw):
    """A few particles in a periodic box (or a channel box), placed at random, on the cell edges
    (multiples of the reach), on the periodic edge, or alone (one particle: zero pairs)."""
    n = draw(st.integers(1, 40))
    lx = draw(st.floats(12.0, 30.0))
    ly = draw(st.floats(12.0, 30.0))
    periodic = draw(st.booleans())
    where = draw(st.sampled_from(["random", "cells", "edge", "far"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    reach = 2.1 + 0.5
    if where == "random":
        x = rng.uniform(0, 1, (n, 2)) * [lx, ly]
    elif where == "cells":          # on the edges of cells of side reach, some of them coincident pairs apart
        k = rng.integers(0, int(min(lx, ly) // reach), (n, 2))
        x = k * reach + rng.choice([0.0, 0.8, 1.0], (n, 2))
    elif where == "edge":           # on and next to the periodic edge x = 0 = lx
        x = np.column_stack([rng.choice([0.0, 1e-12, lx - 1e-9, lx - 0.7, 0.7], n), rng.uniform(0, ly, n)])
    else:                           # farther apart than the reach: zero pairs
        x = np.column_stack([np.arange(n) * 3.0 * reach % lx, (np.arange(n) * 3.0 * reach // lx) * 3.0 * reach])
        x[:, 1] %= ly
        n = len(x)
    # no two particles at one point (eq. (14) is singular at r = 0)
    x = np.unique(np.round(x, 9), axis=0)
    x[:, 0] %= lx
    kind = rng.choice([FLUID, FLUID, FLUID, WALL], len(x)).astype(np.int8)
    return x, kind, Box(lx=lx, y_lo=0.0, y_hi=ly, periodic_y=periodic)


@pytest.mark.property
@settings(max_examples=40, deadline=None)
@given(cfg=loose_particles(), sharp=st.booleans())
def test_spline_compiled_equals_numpy_on_loose_particles(cfg, sharp):
    """One particle, zero pairs, particles on the cell edges and on the periodic edge, with the smooth
    cut-off (14) and the sharp one of the repulsive contact."""
    x, kind, box = cfg
    if 2 * 2.6 > box.lx or (box.periodic_y and 2 * 2.6 > box.ly):
        return
    s = ParticleState(x, np.zeros_like(x), 1.0, kind)
    kinds = ((FLUID, FLUID), (FLUID, WALL))
    sim = Simulation(s, box, [SplineForce(1.0, 1.0, 1.0 if sharp else 2.1, kinds=kinds)], LeapFrog(0.01), skin=0.5)
    assert_twins(sim)


@pytest.mark.property
@settings(max_examples=30, deadline=None)
@given(cfg=loose_particles(), shear=st.booleans())
def test_sph_compiled_equals_numpy_on_loose_particles(cfg, shear):
    """The same awkward configurations through the SPH passes (core term, walls as boundary particles)."""
    from refsim_sph.force import SPHForce
    x, kind, box = cfg
    if 2 * 2.8 > box.lx or (box.periodic_y and 2 * 2.8 > box.ly):
        return
    rng = np.random.default_rng(len(x))
    s = ParticleState(x, rng.normal(0, 0.1, x.shape) * (kind == FLUID)[:, None], 1.0, kind)
    f = SPHForce(m=1.0, h=2.5, rho0=1.0, B=6 / 7, nu=1.4, eps_a2=1e-3, f_core=1.0, a_core=1.0,
                 members="boundary", shear_correction=shear)
    sim = Simulation(s, box, [f], LeapFrog(0.01), skin=0.3)
    assert_twins(sim)


def test_zero_pairs_and_one_particle_leave_the_forces_zero():
    _numba()
    s = ParticleState(np.array([[1.0, 1.0]]), np.zeros((1, 2)), 1.0, FLUID)
    sim = Simulation(s, Box(lx=20.0, y_lo=0.0, y_hi=20.0), [SplineForce(1.0, 1.0, 2.1)], LeapFrog(0.01), skin=0.5)
    out = assert_twins(sim)
    assert not out["f"].any()


# --------------------------------------------------------------------------- whole runs
TIMING = {"wall_seconds", "cpu_seconds", "particle_steps_per_second"}


def _compare(a, b, path=""):
    """Every number of two result.json trees to 1e-9 relative (of the largest magnitude of its array)."""
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _compare(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list) and a and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in a):
        x, y = np.asarray(a, float), np.asarray(b, float)
        scale = float(np.nanmax(np.abs(x))) if x.size else 0.0
        np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-9 * scale, err_msg=path)
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for k, (u, v) in enumerate(zip(a, b)):
            _compare(u, v, f"{path}[{k}]")
    elif isinstance(a, float) and isinstance(b, float):
        if np.isnan(a):
            assert np.isnan(b), path
        else:
            assert b == pytest.approx(a, rel=1e-9, abs=1e-300), path
    else:
        assert a == b, path


@pytest.mark.slow
@pytest.mark.parametrize("method,n", [("pd", 1024), ("sph", 900)])
def test_a_200_step_run_gives_the_same_result_with_either_kernel(method, n, tmp_path, tmp_cache):
    """Walls and proppant, 200 steps: every observable of result.json and arrays.npz to 1e-9 relative;
    the result says which kernel ran and numba's version."""
    nb = _numba()
    res = {}
    for k in ("numpy", "compiled"):
        refsim.run(method=method, n_particles=n, concentration=0.15, seed=2, steps=200, profile_every=50,
                   kernel=k, out=tmp_path / k)
        res[k] = json.loads((tmp_path / k / "result.json").read_text())
    a, b = res["numpy"], res["compiled"]
    assert (a["kernel"], a["numba_version"]) == ("numpy", "")
    assert (b["kernel"], b["numba_version"], b["threads"]) == ("compiled", nb.__version__, 1)
    assert a["n_proppant"] > 0 and a["steps"] == 200
    skip = TIMING | {"kernel", "numba_version", "arrays_sha256"}
    a_, b_ = ({k: v for k, v in d.items() if k not in skip} for d in (a, b))
    for d in (a_, b_):
        d["scene"] = {k: v for k, v in d["scene"].items() if k != "kernel"}
        d["parameters"] = {k: v for k, v in d["parameters"].items() if k != "eq_from_cache"}
    _compare(a_, b_)
    with np.load(tmp_path / "numpy" / "arrays.npz") as za, np.load(tmp_path / "compiled" / "arrays.npz") as zb:
        assert set(za.files) == set(zb.files)
        for k in za.files:
            scale = float(np.abs(za[k]).max()) if za[k].size else 0.0
            np.testing.assert_allclose(zb[k], za[k], rtol=1e-9, atol=1e-9 * scale, err_msg=k)


def test_auto_picks_compiled_and_the_result_says_so():
    nb = _numba()
    res = refsim.run(method="pd", n_particles=400, steps=20)
    assert (res.kernel, res.numba_version, res.threads) == ("compiled", nb.__version__, 1)
    res = refsim.run(method="pd", n_particles=400, steps=20, kernel="numpy")
    assert (res.kernel, res.numba_version) == ("numpy", "")


def test_a_resumed_run_keeps_its_kernel(tmp_path):
    """The kernel is not run state (``checkpoint_transient``): a resume chooses it again from the scene."""
    _numba()
    from refsim import runner
    sc = refsim.make_scene(method="pd", n_particles=400, steps=40, kernel="compiled")
    run = runner.start_run(refsim.registry.get_method("pd"), sc)
    run.sim.run(10)
    run.save_checkpoint(tmp_path)
    again = runner.load_checkpoint(tmp_path)
    assert [getattr(fm, "kernel", None) for fm in again.sim.forces] == ["compiled"] * len(again.sim.forces)
    assert again.sim.nlist.kernel == "compiled"


def test_the_kernel_is_not_in_the_scene_hash():
    """A checkpoint written before the ``kernel`` field existed (its scene has none) keeps its hash, and
    one resumes whichever kernel the scene names: the kernel changes how, not what, is computed."""
    from refsim.checkpoint import scene_hash
    sc = refsim.make_scene(method="pd", n_particles=400, steps=40, kernel="numpy")
    old = {k: v for k, v in sc.to_dict().items() if k != "kernel"}
    assert scene_hash(sc) == scene_hash(old) == scene_hash(sc.replace(kernel="auto"))
    assert scene_hash(sc) != scene_hash(sc.replace(seed=sc.seed + 1))


# --------------------------------------------------------------------------- without numba
def test_without_numba_compiled_is_refused_before_any_work_and_auto_is_numpy(monkeypatch):
    """numba hidden: ``kernel = "compiled"`` is a SceneError naming the fast extra, ``auto`` runs NumPy."""
    monkeypatch.setattr(kernels, "_NUMBA", False)
    with pytest.raises(refsim.SceneError) as e:
        refsim.make_scene(method="pd", n_particles=400, steps=5, kernel="compiled")
    assert e.value.field == "kernel" and '".[fast]"' in str(e.value)
    res = refsim.run(method="pd", n_particles=400, steps=5)
    assert (res.kernel, res.numba_version) == ("numpy", "")
    with pytest.raises(refsim.SceneError):
        refsim.make_scene(method="pd", kernel="fast")


def test_cli_kernel_compiled_without_numba_exits_2_with_one_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(kernels, "_NUMBA", False)
    from refsim.cli import main
    code = main(["run", "--method", "pd", "--particles", "400", "--steps", "5", "--kernel", "compiled",
                 "--out", str(tmp_path / "r"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "fast" in err[0]
    assert not (tmp_path / "r").exists()


def test_importing_refsim_does_not_import_numba():
    """numba (and its compile) is paid only by a run that uses the compiled kernel."""
    import subprocess
    code = "import refsim, sys; refsim.make_scene(method='sph'); print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_every_compiled_function_is_cached_on_disk():
    """``cache=True`` on every twin: a second process loads them from numba's cache, compiling nothing."""
    nb = _numba()
    from numba.core.caching import NullCache
    from refsim import compiled
    from refsim_sph import compiled as sph_compiled
    found = 0
    for mod in (compiled, sph_compiled):
        for name in dir(mod):
            f = getattr(mod, name)
            if isinstance(f, nb.core.registry.CPUDispatcher):
                found += 1
                assert not isinstance(f._cache, NullCache), f"{mod.__name__}.{name} is not cached"
    assert found >= 6
