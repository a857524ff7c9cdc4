"""The example third-party plugin in tutorials/refsim-dpd (issue 7).

Two ways in, as a plugin author would use them:

* in-process: ``refsim.registry.register(refsim_dpd)`` (a notebook session), then the
  verification kit and the physics of the DPD force;
* packaged: ``pip install`` the folder and find it through its ``refsim`` entry point from
  a fresh process (``refsim methods``, the kit, ``refsim run --method dpd``).

The pip test installs into a temporary ``--target`` folder seen only by its subprocesses
(``PYTHONPATH``), so the environment running the suite is left as it was.
"""
from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import refsim
from refsim import cli, registry, testing
from refsim.box import Box
from refsim.state import FLUID, WALL

ROOT = Path(__file__).resolve().parents[1]
PLUGIN_DIR = ROOT / "tutorials" / "refsim-dpd"


@pytest.fixture(scope="module")
def dpd():
    """The plugin module, registered in this process for the duration of the module's tests."""
    if str(PLUGIN_DIR) not in sys.path:
        sys.path.insert(0, str(PLUGIN_DIR))
    import refsim_dpd
    ours = not registry.get_plugin_manager().is_registered(refsim_dpd)  # maybe pip-installed already
    registry.register(refsim_dpd, name="refsim-dpd (test)")
    yield refsim_dpd
    if ours:
        registry.unregister(refsim_dpd)


# ------------------------------------------------------------------ registration and the kit
def test_registered_through_the_hooks(dpd):
    assert registry.methods()["dpd"][0] is dpd.DPDMethod
    assert registry.force_models()["dpd"][0] is dpd.DPDForce
    assert "dpd" in refsim.methods()


def test_force_passes_the_kit(dpd):
    testing.check_force_model(dpd.DPDForce.example())


def test_kit_with_a_stiff_wall(dpd):
    """Different fluid-wall amplitude and friction (the method's setting) keep the pair laws."""
    testing.check_force_model(dpd.DPDForce(A_wall=40.0, gamma_wall=40.0))


# ------------------------------------------------------------------ the force itself
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_kernel_equals_plain_loop(dpd, seed):
    """Vectorized kernel == readable double loop, with fluid and wall kinds, to 1e-12 relative."""
    model = dpd.DPDForce(A_wall=40.0, gamma_wall=40.0, seed=seed + 10)
    model.step = 7 + seed
    state, box = testing.lattice_state(model, 7, np.random.default_rng(seed), kinds=[FLUID, WALL],
                                       velocity=2.0)
    fast = testing.total_force(model, state, box)
    plain = dpd.dpd_forces_plain(state.x, state.v, state.kind, box, model)
    assert np.allclose(fast, plain, rtol=0, atol=1e-12 * np.abs(plain).max())


def test_noise_is_symmetric_and_unit_variance(dpd):
    rng = np.random.default_rng(0)
    i, j = rng.integers(0, 10**6, 200_000), rng.integers(0, 10**6, 200_000)
    a = dpd.pair_noise(i, j, 5, 123)
    assert np.array_equal(a, dpd.pair_noise(j, i, 5, 123))           # pair order does not matter
    assert np.abs(a).max() <= np.sqrt(3.0)
    n = len(a)
    assert abs(a.mean()) < 5 / np.sqrt(n)                             # mean 0 (5 sigma)
    assert abs(a.var() - 1.0) < 5 * np.sqrt(0.8 / n)                  # var 1; var of x^2 is 0.8
    for other in (dpd.pair_noise(i, j, 6, 123), dpd.pair_noise(i, j, 5, 124)):  # new step, new seed
        assert abs(np.corrcoef(a, other)[0, 1]) < 5 / np.sqrt(n)


def test_forces_do_not_depend_on_pair_order(dpd):
    """Reversing the pair list (and swapping i, j) changes only the summation order."""
    model = dpd.DPDForce.example()
    state, box = testing.lattice_state(model, 8, np.random.default_rng(3), velocity=2.0)
    sim = testing.make_sim(model, state, box)
    pairs = sim.nlist.update(state, box)
    f1 = np.zeros_like(state.f)
    state.f = f1
    model.add_forces(state, pairs, slice(None))
    from refsim.pairs import Pairs
    rev = Pairs(pairs.j[::-1].copy(), pairs.i[::-1].copy())
    rev.update(state.x, box)
    state.f = np.zeros_like(f1)
    model.add_forces(state, rev, slice(None))
    assert np.allclose(state.f, f1, rtol=0, atol=1e-12 * np.abs(f1).max())


def test_fluctuation_dissipation_gives_kT(dpd):
    """A periodic DPD fluid started at rest heats to kT: <m v^2 / 2> = kT in 2D, within 3 %
    (the time step error of DPD at dt = 0.02 is about 1 %)."""
    model = dpd.DPDForce.example()
    state, box = testing.lattice_state(model, 20, np.random.default_rng(4), kinds=[FLUID], velocity=0.0)
    state.v[:] = 0.0
    sim = testing.make_sim(model, state, box)
    clock = dpd.StepClock(model)
    sim.attach(clock, 1)
    temps = []
    for k in range(400):
        sim.step()
        if k >= 200:
            v = state.v - state.v.mean(axis=0)
            temps.append(0.5 * np.mean(np.einsum("ij,ij->i", v, v)))
    assert abs(np.mean(temps) / model.kT - 1.0) < 0.03, np.mean(temps)
    assert np.allclose(sim.momentum(), 0.0, atol=1e-10)                # started at rest: stays 0


# ------------------------------------------------------------------ the method
def test_method_refuses_proppant_and_says_why(dpd):
    with pytest.raises(refsim.SceneError) as e:
        refsim.make_scene(method="dpd", concentration=0.1)
    assert e.value.field == "concentration" and "proppant" in str(e.value)
    with pytest.raises(refsim.SceneError, match="dt"):
        refsim.make_scene(method="dpd", dt=0.5)


def test_short_run_fills_info_and_is_reproducible(dpd):
    a = refsim.run(method="dpd", n_particles=400, steps=60, seed=3)
    b = refsim.run(method="dpd", n_particles=400, steps=60, seed=3)
    c = refsim.run(method="dpd", n_particles=400, steps=60, seed=4)
    assert a.method == "dpd" and a.steps == 60
    assert np.array_equal(a.series["com_velocity"], b.series["com_velocity"])
    assert not np.array_equal(a.series["com_velocity"], c.series["com_velocity"])
    assert np.isfinite(a.v_av) and a.v_av > 0 and np.isfinite(a.mu_eff)
    assert a.channel_width == pytest.approx(10.0) and a.density == pytest.approx(4.0)
    assert a.f_p == pytest.approx(4.0 * a.parameters["g"])
    for key in ("A", "A_wall", "gamma", "gamma_wall", "kT", "rc", "dt", "g", "mu_estimate"):
        assert key in a.parameters


def test_resume_from_a_pickled_run_is_bit_identical(dpd):
    """The step clock and the noise seed travel with a checkpoint: same numbers after resuming."""
    import pickle
    from refsim import runner
    sc = refsim.make_scene(method="dpd", n_particles=400, steps=80, seed=5)
    method = registry.get_method("dpd")
    whole = runner.run_simulation(method, sc)
    run = runner.start_run(method, sc)
    run.sim.run(35)
    resumed = runner.finish(pickle.loads(pickle.dumps(run)))
    assert np.array_equal(whole.series["com_velocity"], resumed.series["com_velocity"])


def test_build_holds_only_what_the_scene_needs(dpd):
    sc = refsim.make_scene(method="dpd", n_particles=400, steps=1)
    sim = dpd.DPDMethod().build(sc, np.random.default_rng(0))
    assert sim.thermostat is None and sim.bodies is None
    assert [type(f).__name__ for f in sim.forces] == ["DPDForce"]
    for key in ("channel_width", "channel_width_definition", "f_p", "density", "concentration", "n_proppant",
                "default_max_time", "min_time", "sample_every", "profile_every", "y_bounds",
                "overlap_tolerance", "parameters"):
        assert getattr(sim.info, key) is not None or key == "overlap_tolerance", key
    assert np.isfinite(sim.speed_limit)


# ------------------------------------------------------------------ packaged: pip + entry point
def _env(target):
    env = dict(os.environ, PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INPUT="1")
    env["PYTHONPATH"] = os.pathsep.join([str(target)] + [p for p in [env.get("PYTHONPATH")] if p])
    return env


def _can_build_offline() -> bool:
    """setuptools can build the wheel without fetching anything (>= 70.1, or the wheel package)."""
    if importlib.util.find_spec("setuptools") is None:
        return False
    import setuptools
    major, minor = (int(x) for x in setuptools.__version__.split(".")[:2])
    return (major, minor) >= (70, 1) or importlib.util.find_spec("wheel") is not None


NETWORK_HINTS = ("Could not find a version", "No matching distribution", "Failed to establish",
                 "Temporary failure in name resolution", "Network is unreachable", "ProxyError",
                 "connection", "Connection")


def test_planned_benchmarked_and_labelled_with_no_core_line_naming_it(dpd, tmp_path, monkeypatch):
    """The example plugin declares its label, colour and cost model exactly as the built-ins do:
    `--rtol` plans it from its cost model, the benchmark times it (at c = 0, the only c it runs),
    a sweep plot labels it, and no line of the core names it."""
    from refsim import bench, plots
    from refsim.cli import plot as cli_plot
    from refsim.plan import plan_run
    p = plan_run("dpd", 0.0, 0.05)
    assert p.n_particles >= 400 and 0 < p.cpu_seconds < 600 and p.dt == dpd.method.DT
    rc = cli.main(["run", "--method", "dpd", "--rtol", "0.5", "--particles", "400", "--quiet", "--no-plot",
                   "--out", str(tmp_path / "planned")])
    assert rc == 0 and (tmp_path / "planned" / "result.json").exists()
    assert "dpd" in registry.particle_methods()
    row = bench.throughput_case("dpd", 400, 0.0, seconds=0.2)
    assert row["method"] == "dpd" and row["particle_steps_per_second"] > 0
    drawn = []
    monkeypatch.setattr(plots, "relative_viscosity", lambda panels, path, caption="": drawn.extend(panels))
    sweep_dir = tmp_path / "sweep"      # the plot draws the runs themselves (issue 31), so a real tiny sweep
    from refsim import sweep as sw
    sw.sweep(["dpd"], [0.0], 1, out=sweep_dir, particles=(400,), steps=20, progress=False, workers=1)
    assert cli_plot._plot_sweep(sweep_dir, summary_only=True) == 0
    (label, _, _, _, _, colour), = drawn[0][1]
    assert label.startswith("DPD, N = 400") and colour == "tab:purple"
    core = Path(refsim.__file__).parent
    named = [f"{f.relative_to(core)}:{k + 1}" for f in core.rglob("*.py")
             for k, line in enumerate(f.read_text().splitlines()) if "dpd" in line.lower()]
    assert not named, named


@pytest.mark.slow
def test_pip_installed_plugin_found_through_its_entry_point(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(PLUGIN_DIR, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    target = tmp_path / "site"
    cmd = [sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", "--target", str(target), str(src)]
    if _can_build_offline():
        cmd.insert(4, "--no-build-isolation")
    p = subprocess.run(cmd, capture_output=True, text=True, env=_env(target), timeout=300)
    if p.returncode != 0:
        if "--no-build-isolation" not in cmd and any(h in p.stdout + p.stderr for h in NETWORK_HINTS):
            pytest.skip("pip needs the network to fetch setuptools for an isolated build and has none "
                        "(install setuptools>=70.1 or the wheel package to build offline)")
        pytest.fail(f"pip install failed:\n{p.stdout}\n{p.stderr}")

    def run(*args):
        return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=tmp_path,
                              env=_env(target), timeout=300)

    m = run("-m", "refsim.cli", "methods")
    assert m.returncode == 0, m.stderr
    assert any(line.split()[0] == "dpd" and "plugin dpd (refsim_dpd)" in line for line in m.stdout.splitlines()), \
        m.stdout
    kit = run("-c", "import refsim_dpd, pathlib; from refsim import registry, testing\n"
                    "cls, plugin = registry.force_models()['dpd']\n"
                    "assert plugin == 'dpd', plugin\n"
                    f"assert pathlib.Path(refsim_dpd.__file__).is_relative_to({str(target)!r})\n"
                    "testing.check_force_model(cls.example()); print('kit passed')")
    assert kit.returncode == 0 and "kit passed" in kit.stdout, kit.stderr
    out = tmp_path / "run"
    r = run("-m", "refsim.cli", "run", "--method", "dpd", "--particles", "400", "--steps", "200",
            "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "result.json").read_text())
    assert res["method"] == "dpd" and res["steps"] == 200 and res["v_av"] > 0
    bad = run("-m", "refsim.cli", "run", "--method", "dpd", "--concentration", "0.1", "--steps", "10",
              "--out", str(tmp_path / "bad"))
    assert bad.returncode == 2 and "concentration" in bad.stderr and "proppant" in bad.stderr
