"""Sweeps: closed forms through the summary, resuming after kills, executors, bad input (refsim.sweep)."""
from __future__ import annotations

import csv
import json
import os
import random
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import refsim
from refsim import analysis, hookimpl, registry, sweep as sw, theory
from refsim.cli import main
from refsim.simulation import DivergenceError
from refsim_analytic.method import AnalyticMethod


# --------------------------------------------------------------------------- a seed-dependent test method
class NoisyMethod(AnalyticMethod):
    """The analytic answer times a seed-dependent factor 1 + 0.05 z, after a seed-dependent sleep of
    about REFSIM_TEST_DELAY seconds (so runs finish out of plan order); diverges at c = 0.25."""

    name = "noisy"

    def run(self, scene, *, progress=None, out=None, checkpoint_every=None):
        if scene.concentration == 0.25:
            raise DivergenceError(3, "a test divergence", [1, 2])
        res = super().run(scene)
        rng = np.random.default_rng([scene.seed, round(scene.concentration * 1e6), scene.n_particles])
        z = rng.standard_normal()
        time.sleep(float(os.environ.get("REFSIM_TEST_DELAY", "0.02")) * rng.uniform(0.2, 1.8))
        res.mu_eff *= 1 + 0.05 * z
        res.v_av /= 1 + 0.05 * z
        res.mu_eff_stderr = 0.01 * res.mu_eff
        res.series = {"time": np.arange(8.0), "com_velocity": res.v_av * (1 + 0.01 * rng.standard_normal(8))}
        if out is not None:
            res.save(out)
        return res


class _NoisyPlugin:
    @hookimpl
    def refsim_register_methods(self):
        return [NoisyMethod]


NOISY = _NoisyPlugin()


@pytest.fixture
def noisy():
    registry.register(NOISY, name="test-noisy")
    yield "noisy"
    registry.unregister(NOISY)


def read_csv(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


CS = [0.0, 0.1, 0.2, 0.3]


# --------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("model, law", [("fit34", theory.fit34), ("einstein", theory.einstein)])
def test_analytic_summary_equals_closed_forms(tmp_path, model, law):
    rows = sw.sweep("analytic", [0.3, 0.05, 0.15], 3, particles=[900, 1600], out=tmp_path / "s",
                    workers=2, progress=False, viscosity_model=model)
    csv_rows = read_csv(tmp_path / "s" / "summary.csv")
    assert [r["concentration"] for r in csv_rows] == ["0.0", "0.05", "0.15", "0.3"] * 2  # c = 0 added, sorted
    assert len(rows) == len(csv_rows) == 8
    mu0 = refsim.run(method="analytic", n_particles=900).mu_eff
    for r in csv_rows:
        c = float(r["concentration"])
        assert int(r["runs"]) == 3
        assert abs(float(r["mu_rel"]) - law(c)) < 1e-12
        assert float(r["mu_rel_std"]) < 1e-12 and float(r["mu_rel_err"]) < 1e-12
        assert abs(float(r["mu_eff"]) / (mu0 * law(c)) - 1) < 1e-12
        assert abs(float(r["c_placed"]) - c) < 1e-15
    fit = sw.fit_sweep(tmp_path / "s")["cubic"]
    assert [f["n_particles"] for f in fit] == [900, 1600]
    for f in fit:
        assert abs(f["k"] - (28.5 if model == "fit34" else 0.0)) < 1e-9 and not f["weighted"]


def test_fit_power_law_over_body_forces(tmp_path, capsys):
    """Newtonian closed form: v_av is linear in f_p, so (13) gives n = 1 and M = mu_s(c)."""
    assert main(["sweep", "--method", "analytic", "--concentrations", "0,0.2", "--seeds", "1",
                 "--particles", "900", "--body-forces", "1e-4,2e-4,4e-4", "--out", str(tmp_path / "s"),
                 "--workers", "1", "--quiet"]) == 0
    rows = read_csv(tmp_path / "s" / "summary.csv")
    assert {r["body_force"] for r in rows} == {"0.0001", "0.0002", "0.0004"}
    assert all(abs(float(r["mu_rel"]) - theory.fit34(float(r["concentration"]))) < 1e-12 for r in rows)
    capsys.readouterr()
    assert main(["fit", str(tmp_path / "s")]) == 0
    text = capsys.readouterr().out
    assert "k = 28.5" in text and "n = 1 +-" in text
    mu0 = refsim.run(method="analytic", n_particles=900).mu_eff
    for f in sw.fit_sweep(tmp_path / "s")["power_law"]:
        assert abs(f["n"] - 1) < 1e-9
        assert abs(f["M"] / (mu0 * theory.fit34(f["concentration"])) - 1) < 1e-9


def test_weighted_fit_recovers_k_and_propagates_reference_error():
    """Synthetic summary rows: mu_rel on 1 + 2c + k c^3 exactly -> the GLS k, error grows with the c=0 error."""
    def rows(s0):
        out = [{"concentration": 0.0, "c_placed": 0.0, "mu_rel": 1.0, "mu_eff": 1.0, "mu_eff_std": s0 * 2,
                "runs": 4}]
        for c in (0.1, 0.2, 0.3):
            r = 1 + 2 * c + 20 * c ** 3
            out.append({"concentration": c, "c_placed": c, "mu_rel": r, "mu_eff": r, "mu_eff_std": 0.02 * r * 2,
                        "runs": 4})
        return out
    a, b = analysis.fit_cubic(rows(0.001)), analysis.fit_cubic(rows(0.05))
    assert a["weighted"] and abs(a["k"] - 20) < 1e-9 and a["chi2_dof"] < 1e-12
    assert b["k_err"] > a["k_err"] > 0


# --------------------------------------------------------------------------- resuming
def test_half_written_runs_are_redone(tmp_path, noisy):
    out = tmp_path / "s"
    args = dict(methods=noisy, concentrations=CS, seeds=2, particles=[900], out=out, workers=2, progress=False)
    sw.sweep(**args)
    first = read_csv(out / "summary.csv")
    runs = out / "runs"
    (runs / "noisy_c0.1_N900_gdef_s0" / "result.json").write_text('{"method": "noisy", "conc')   # truncated
    (runs / "noisy_c0.2_N900_gdef_s1" / "result.json").unlink()                                    # only npz left
    (runs / "noisy_c0.2_N900_gdef_s1" / ".result.json.abc.tmp").write_text("{")                    # stray tmp
    d = json.loads((runs / "noisy_c0.3_N900_gdef_s0" / "result.json").read_text())
    d["scene"]["seed"] = 7                                                                          # another scene
    (runs / "noisy_c0.3_N900_gdef_s0" / "result.json").write_text(json.dumps(d))
    (runs / "noisy_c0_N900_gdef_s1" / "arrays.npz").write_bytes(b"PK\x03\x04")                      # truncated npz
    (out / ".summary.csv.xyz.tmp").write_text("method")
    redone = []
    sw.sweep(**{**args, "progress": lambda done, total, key, res: redone.append(key)})
    assert sorted(redone) == ["noisy_c0.1_N900_gdef_s0", "noisy_c0.2_N900_gdef_s1", "noisy_c0.3_N900_gdef_s0",
                              "noisy_c0_N900_gdef_s1"]
    assert read_csv(out / "summary.csv") == first
    assert not list(out.rglob("*.tmp"))
    again = []
    sw.sweep(**{**args, "progress": lambda *a: again.append(a)})
    assert again == []                                      # nothing left to do


@pytest.mark.parametrize("workers", [1, 2])
def test_failed_runs_are_reported_summarised_and_retried(tmp_path, noisy, workers):
    out = tmp_path / "s"
    args = dict(methods=noisy, concentrations=[0.0, 0.1, 0.25], seeds=2, particles=[900], out=out,
                workers=workers, progress=False)
    with pytest.raises(sw.SweepError, match=r"2 of 6 runs failed.*noisy_c0.25_N900_gdef_s0: DivergenceError: "
                                            r"run diverged at step 3: a test divergence"):
        sw.sweep(**args)
    rows = {r["concentration"]: r for r in read_csv(out / "summary.csv")}
    assert rows["0.25"]["runs"] == "0" and rows["0.25"]["mu_rel"] == "nan"
    assert rows["0.1"]["runs"] == "2" and float(rows["0.1"]["mu_rel"]) > 0
    retried = []
    with pytest.raises(sw.SweepError):
        sw.sweep(**{**args, "progress": lambda done, total, key, res: retried.append(key)})
    assert sorted(retried) == ["noisy_c0.25_N900_gdef_s0", "noisy_c0.25_N900_gdef_s1"]


def _driver(tmp_path):
    drive = tmp_path / "drive.py"
    drive.write_text("import sys\n"
                     f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
                     "import refsim.registry, test_sweep\n"
                     "refsim.registry.register(test_sweep.NOISY, name='test-noisy')\n"
                     "from refsim.cli import main\n"
                     "sys.exit(main(sys.argv[1:]))\n")
    return drive


def _pd_ready():
    try:
        refsim.run(method="pd", n_particles=1600, concentration=0.1, steps=2)
        return True
    except (NotImplementedError, ImportError, refsim.SceneError):
        return False


def test_a_run_with_a_checkpoint_continues_from_it(tmp_path):
    if not _pd_ready():
        pytest.skip("pd is not runnable yet")
    from refsim.registry import get_method
    from refsim.runner import start_run
    kw = dict(method="pd", concentration=0.1, n_particles=1600, seed=3, body_force=None, steps=80)
    whole = sw.run_one(kw, str(tmp_path / "whole"))
    run = start_run(get_method("pd"), refsim.make_scene(**kw))
    run.sim.run(40)                                   # a sweep killed half-way through this run
    run.save_checkpoint(tmp_path / "half")
    (tmp_path / "half" / ".result.json.x.tmp").write_text("{")
    res = sw.run_one(kw, str(tmp_path / "half"))
    assert res.steps == 80 and res.v_av == whole.v_av and res.mu_eff == whole.mu_eff
    assert not list((tmp_path / "half").glob("*.tmp")) and not (tmp_path / "half" / "checkpoint.npz").exists()
    assert sw.load_done(tmp_path / "half", json.loads(json.dumps(refsim.make_scene(**kw).to_dict())))


@pytest.mark.slow
def test_a_running_run_of_a_sweep_reports_its_progress_and_the_same_numbers(tmp_path, monkeypatch, capfd):
    """A sweep's worker prints where its run is (``<run>: step k/K ...``) every RUN_PROGRESS_EVERY s
    while it goes on, through the CLI and its process pool (the runner reports about once a second:
    a run of a few seconds); the lines change no number, and --quiet has none."""
    if not _pd_ready():
        pytest.skip("pd is not runnable yet")
    monkeypatch.setattr(sw, "RUN_PROGRESS_EVERY", 0.0)
    argv = ["sweep", "--method", "pd", "--concentrations", "0", "--seeds", "1", "--particles", "1600",
            "--steps", "4000", "--workers", "1", "--out"]
    assert main(argv + [str(tmp_path / "loud")]) == 0
    err = capfd.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("pd_c0_N1600_gdef_s0: step ")]
    assert len(lines) >= 1 and all("/4000 (" in ln and "ETA" in ln for ln in lines), err
    assert err.index(lines[0]) < err.index("pd_c0_N1600_gdef_s0: mu_eff")      # before it is done
    assert main(argv + [str(tmp_path / "quiet"), "--quiet"]) == 0
    assert capfd.readouterr().err == ""
    loud, quiet = (refsim.Result.load(tmp_path / f / "runs" / "pd_c0_N1600_gdef_s0") for f in ("loud", "quiet"))
    assert (loud.v_av, loud.mu_eff) == (quiet.v_av, quiet.mu_eff)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["noisy", "pd"])
def test_sweep_killed_at_random_moments_resumes_to_the_same_numbers(tmp_path, method, noisy):
    """SIGKILL the `refsim sweep` process a few times at random moments, re-run the same command:
    every run is present exactly once and the summary equals an uninterrupted sweep's."""
    if method == "pd" and not _pd_ready():
        pytest.skip("pd is not runnable yet")
    common = ["--method", method, "--seeds", "2", "--workers", "2", "--quiet"]
    if method == "noisy":
        common += ["--concentrations", "0,0.1,0.2,0.3", "--particles", "900"]
    else:   # ~1 s per run
        common += ["--concentrations", "0,0.1,0.15", "--particles", "1600", "--steps", "600"]
    env = {**os.environ, "REFSIM_TEST_DELAY": "0.4"}
    cmd = [sys.executable, str(_driver(tmp_path))]
    ref = subprocess.run(cmd + ["sweep", *common, "--out", str(tmp_path / "ref")], env=env, capture_output=True)
    assert ref.returncode == 0, ref.stderr.decode()
    rnd = random.Random(1234)
    out = tmp_path / "killed"
    kills = 0
    for _ in range(4):
        before = len(list(out.glob("runs/*/result.json")))
        proc = subprocess.Popen(cmd + ["sweep", *common, "--out", str(out)], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        # kill mid-sweep: at a random moment after this attempt has finished a run (a fixed sleep
        # let a fast machine finish the whole sweep first, and then nothing was killed)
        t0 = time.monotonic()
        while proc.poll() is None and len(list(out.glob("runs/*/result.json"))) <= before \
                and time.monotonic() - t0 < 60:
            time.sleep(0.02)
        time.sleep(rnd.uniform(0.0, 0.3))
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            kills += 1
        proc.wait()
        time.sleep(0.2)  # let the workers die with it
    assert kills >= 1
    final = subprocess.run(cmd + ["sweep", *common, "--out", str(out)], env=env, capture_output=True)
    assert final.returncode == 0, final.stderr.decode()
    plan = sw.read_sweep(out)
    keys = sorted(sw.run_key(k["method"], k["concentration"], k["n_particles"], k["body_force"], k["seed"])
                  for k in sw.sweep_scenes(plan))
    assert sorted(p.name for p in (out / "runs").iterdir()) == keys
    assert all(res is not None for _, res in sw.results(out))
    assert not list(out.rglob("*.tmp")) and not list(out.rglob("checkpoint.npz"))
    assert read_csv(out / "summary.csv") == read_csv(tmp_path / "ref" / "summary.csv")  # no timings in it


# --------------------------------------------------------------------------- executors
def test_same_numbers_whatever_the_executor(tmp_path, noisy):
    args = dict(methods=noisy, concentrations=CS, seeds=3, particles=[900], progress=False)
    a = sw.sweep(out=tmp_path / "procs", workers=2, **args)
    b = sw.sweep(out=tmp_path / "one", workers=1, **args)
    with ThreadPoolExecutor(4) as ex:
        c = sw.sweep(out=tmp_path / "threads", executor=ex, **args)
    assert a == b == c
    assert read_csv(tmp_path / "procs" / "summary.csv") == read_csv(tmp_path / "threads" / "summary.csv")
    assert all(r["mu_rel_std"] > 0 for r in a)  # the numbers do depend on the seed


def test_dask_local_cluster_gives_the_same_numbers(tmp_path, noisy):
    distributed = pytest.importorskip("distributed")
    args = dict(methods=noisy, concentrations=CS, seeds=2, particles=[900], progress=False)
    local = sw.sweep(out=tmp_path / "local", workers=2, **args)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        remote = sw.sweep(out=tmp_path / "dask", scheduler=cluster.scheduler_address, **args)
    assert remote == local


def test_missing_dask_is_a_clear_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)   # import distributed -> ImportError
    code = main(["sweep", "--method", "analytic", "--concentrations", "0,0.1", "--seeds", "1",
                 "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp_path / "s")])
    assert code == 2 and "dask" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("argv, field", [
    (["--method", "nope", "--concentrations", "0,0.1", "--seeds", "2"], "method"),
    (["--method", "analytic,nope", "--concentrations", "0,0.1", "--seeds", "2"], "method"),
    (["--method", "analytic", "--concentrations", "0,0.7", "--seeds", "2"], "concentration"),
    (["--method", "analytic", "--concentrations", "0;0.1", "--seeds", "2"], "--concentrations"),
    (["--method", "analytic", "--concentrations", "0,,0.1", "--seeds", "2"], "--concentrations"),
    (["--method", "analytic", "--concentrations", "0,0.1,0.1", "--seeds", "2"], "concentrations"),
    (["--method", "analytic", "--concentrations", "0,0.1", "--seeds", "0"], "--seeds"),
    (["--method", "analytic", "--concentrations", "0,0.1", "--seeds", "two"], "--seeds"),
    (["--method", "analytic", "--concentrations", "0,0.1", "--seeds", "2", "--particles", "9x"], "--particles"),
    (["--method", "analytic", "--concentrations", "0,0.1", "--seeds", "2", "--particles", "10"], "n_particles"),
    (["--method", "analytic", "--concentrations", "0,0.1", "--seeds", "2", "--rtol", "5"], "rtol"),
    (["--method", "analytic", "--concentrations", "0,0.1", "--seeds", "2", "--workers", "0"], "--workers"),
])
def test_bad_input_exits_2_before_any_folder(tmp_path, capsys, argv, field):
    out = tmp_path / "s"
    assert main(["sweep", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"refsim: error: {field} =")
    assert not out.exists()


def test_a_different_plan_in_the_same_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "s"
    base = ["sweep", "--method", "analytic", "--seeds", "2", "--particles", "900", "--out", str(out), "--quiet"]
    assert main(base + ["--concentrations", "0,0.1"]) == 0
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    capsys.readouterr()
    assert main(base + ["--concentrations", "0,0.2"]) == 2
    err = capsys.readouterr().err
    assert "out =" in err and "concentrations" in err and "--overwrite" in err
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before        # untouched
    assert main(base + ["--concentrations", "0,0.2", "--overwrite"]) == 0
    assert sorted(p.name for p in (out / "runs").iterdir()) == [
        "analytic_c0.2_N900_gdef_s0", "analytic_c0.2_N900_gdef_s1", "analytic_c0_N900_gdef_s0",
        "analytic_c0_N900_gdef_s1"]
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert main(base[:-3] + ["--out", str(other), "--concentrations", "0,0.2"]) == 2   # not a sweep folder


def test_a_sweep_grows_in_place_keeping_its_runs(tmp_path, capsys):
    """More seeds and concentrations in the same folder: only the new runs run (a study extended
    from 3 to 5 seeds, or a committed study resumed on another machine with one more N)."""
    out = tmp_path / "s"
    base = ["sweep", "--method", "analytic", "--particles", "900", "--out", str(out), "--quiet"]
    assert main(base + ["--concentrations", "0,0.1", "--seeds", "2"]) == 0
    kept = {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("result.json")}
    assert len(kept) == 4
    capsys.readouterr()
    assert main(base[:-1] + ["--concentrations", "0,0.1,0.2", "--seeds", "3"]) == 0
    assert "9 runs, 4 already done, 5 to run" in capsys.readouterr().err
    assert {p: p.stat().st_mtime_ns for p in kept} == kept
    assert [int(r["runs"]) for r in read_csv(out / "summary.csv")] == [3, 3, 3]
    assert sw.read_sweep(out)["seeds"] == [0, 1, 2]
    # a change of run fields is not growth
    assert main(base + ["--concentrations", "0,0.1,0.2", "--seeds", "3", "--rtol", "0.05"]) == 2


def test_two_sweeps_never_share_a_folder(tmp_path, capsys):
    fcntl = pytest.importorskip("fcntl")
    out = tmp_path / "s"
    argv = ["sweep", "--method", "analytic", "--concentrations", "0,0.1", "--seeds", "1", "--out", str(out)]
    assert main(argv + ["--quiet"]) == 0
    with open(out / ".lock", "a") as fh:          # as a running sweep holds it
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main(argv) == 2
        assert "no other sweep is running" in capsys.readouterr().err
    assert main(argv + ["--quiet"]) == 0            # released (also by kill -9: the OS drops it)


def test_a_run_saved_before_new_scene_fields_stays_done(tmp_path, capsys):
    """A committed study must survive refsim growing: a result.json whose scene lacks fields added
    since (their defaults keep the old behaviour) still counts as done; a changed field does not."""
    out = tmp_path / "s"
    base = ["sweep", "--method", "analytic", "--concentrations", "0,0.1", "--seeds", "1", "--out", str(out)]
    assert main(base + ["--quiet"]) == 0
    for res in (out / "runs").rglob("result.json"):
        d = json.loads(res.read_text())
        for k in ("carrier", "behavior_index", "consistency", "start_mu_rel"):
            d["scene"].pop(k)                       # as written by the version before these fields
        res.write_text(json.dumps(d))
    capsys.readouterr()
    assert main(base) == 0
    assert "2 runs, 2 already done, 0 to run" in capsys.readouterr().err
    res = next((out / "runs").rglob("result.json"))
    d = json.loads(res.read_text())
    d["scene"]["radius_ratio"] = 0.06
    res.write_text(json.dumps(d))
    assert main(base) == 0
    assert "2 runs, 1 already done, 1 to run" in capsys.readouterr().err
