"""Run folders and inputs a user can trust (issue 15): bad values refused before any work."""
import numpy as np
import pytest

import refsim
from refsim.cli import main


@pytest.mark.parametrize("k", ["0", "-1"])
def test_checkpoint_every_below_one_is_refused_before_any_work(tmp_path, capsys, k):
    out = tmp_path / "run"
    assert main(["run", "--method", "analytic", "--checkpoint-every", k, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "checkpoint_every" in err
    assert not out.exists()


@pytest.mark.parametrize("k", [0, -1, 2.5, True, "5"])
def test_checkpoint_every_must_be_a_whole_number_in_the_api(k):
    with pytest.raises(refsim.SceneError, match="checkpoint_every"):
        refsim.run(method="analytic", checkpoint_every=k)
    assert refsim.run(method="analytic", checkpoint_every=np.int64(3)).mu_eff > 0


@pytest.mark.parametrize("dt", ["1e-300", "1e-320"])
def test_steps_from_time_over_dt_are_capped(tmp_path, capsys, dt):
    """--dt 1e-300 --time 1 would start 1e300 steps, 1e-320 overflowed: exit 2, one line, no steps."""
    out = tmp_path / "run"
    assert main(["run", "--method", "pd", "--particles", "400", "--dt", dt, "--time", "1", "--out", str(out),
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "time = 1.0" in err and "steps" in err
    assert not (out / "result.json").exists()


def _run(out, *extra):
    return main(["run", "--method", "analytic", "--out", str(out), "--quiet", *extra])


def test_an_out_folder_under_a_file_or_a_dangling_link_is_refused_before_any_work(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    assert _run(tmp_path / "file" / "run") == 2
    (tmp_path / "link").symlink_to(tmp_path / "nowhere")
    assert _run(tmp_path / "link") == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and "create and write" in err[0] and "dangling" in err[1]
    assert not (tmp_path / "nowhere").exists()


def test_a_non_empty_folder_that_is_no_run_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    assert _run(out) == 2
    assert "thesis.tex" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]
    assert _run(out, "--overwrite") == 0 and (out / "result.json").exists()


def test_temporaries_of_a_killed_write_are_removed_by_the_next_run(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / ".result.json.abc123.tmp").write_text("half")
    assert _run(out) == 0
    assert not list(out.glob(".*.tmp")) and (out / "result.json").exists()
    assert _run(out) == 0                      # the same scene again: accepted


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_stops_a_run_with_a_checkpoint_and_says_how_to_resume(tmp_path, sig):
    """SIGINT/SIGTERM to `refsim run`: a checkpoint after the current step (no waiting for the
    60 s one), one line saying how to resume, exit 130; the checkpoint is whole and readable."""
    import signal
    import subprocess
    import sys
    import time
    from refsim import checkpoint
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "refsim.cli", "run", "--method", "pd", "--particles", "400",
                          "--seed", "4", "--steps", "1000000", "--quiet", "--out", str(out)],
                         stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not out.exists() and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.1)
    time.sleep(2.0)                      # into the stepping
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert err.count("\n") == 1 and f"{sig} at step" in err and f"refsim run --resume {out}" in err
    assert not (out / "result.json").exists()
    assert 0 < checkpoint.read(out / "checkpoint.npz").info["step"] < 1000000


def test_a_signal_mid_chunk_stops_at_that_step_and_resumes_to_the_same_numbers(tmp_path, monkeypatch):
    """A signal is heard after the step it arrives in, not at the end of a 200-step chunk (at N = 8e4 a
    chunk outlasts a sweep's 8 s grace); the resumed run's chunks end at the uninterrupted run's steps
    (checks, checkpoints and reports where they would have been) and its numbers are the same."""
    import signal
    from refsim.registry import get_method
    from refsim.runner import resume, start_run
    from refsim.simulation import Simulation
    ends = []
    real = Simulation.run
    monkeypatch.setattr(Simulation, "run", lambda sim, n, *a, **k: (real(sim, n, *a, **k), ends.append(sim.step_count)))
    kw = dict(method="pd", n_particles=400, seed=4, steps=700)
    whole = refsim.run(**kw)
    assert ends == [200, 400, 600, 700]
    ends.clear()
    run = start_run(get_method("pd"), refsim.make_scene(**kw))

    def interrupted():                   # asked after every step: a SIGINT during step 250
        return signal.SIGINT if run.sim.step_count == 250 else None
    run.advance(checkpoint_dir=tmp_path, checkpoint_every=10 ** 6, interrupted=interrupted)
    assert run.sim.step_count == 250 and not run.done and ends == [200, 250]
    run.save_checkpoint(tmp_path)
    ends.clear()
    res = resume(tmp_path)
    assert ends == [400, 600, 700]
    assert (res.v_av, res.mu_eff, res.steps) == (whole.v_av, whole.mu_eff, whole.steps)
    assert np.array_equal(res.series["com_velocity"], whole.series["com_velocity"])


def test_resume_refuses_flags_it_would_ignore(tmp_path, capsys):
    assert main(["run", "--resume", str(tmp_path), "--steps", "5", "--method", "sph", "--out", "x"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--steps" in err and "--method" in err and "--out" in err


@pytest.mark.parametrize("argv, word", [(["--seeds", "1e12"], "seeds"), (["--seeds", "30000000"], "seeds"),
                                        (["--seeds", "2", "--workers", "1000000"], "--workers")])
def test_sweep_sizes_are_bounded_before_any_work(tmp_path, capsys, argv, word):
    import time
    t0 = time.monotonic()
    out = tmp_path / "s"
    assert main(["sweep", "--method", "analytic", "--concentrations", "0", *argv, "--out", str(out)]) == 2
    assert time.monotonic() - t0 < 5 and word in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("what", ["folder", "device", "fd", "huge"])
def test_a_scene_path_that_is_no_toml_file_is_one_clear_error(tmp_path, capsys, what):
    if what == "fd":
        with pytest.raises(refsim.SceneError, match="a path"):
            refsim.make_scene(1)             # would read and close stdout
        return
    path = {"folder": str(tmp_path), "device": "/dev/zero"}.get(what)
    if what == "huge":
        path = str(tmp_path / "big.toml")
        with open(path, "w") as fh:
            fh.write("# " + "x" * (2 << 20) + "\n")
    assert main(["run", path, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "scene file" in err


@pytest.mark.slow
@pytest.mark.parametrize("inherited", ["default", "ignored"])
def test_ctrl_c_to_a_sweep_stops_dispatching_checkpoints_and_summarises(tmp_path, inherited):
    """Ctrl-C (SIGINT to the process group) of a sweep of long runs: no queued run starts its work,
    the running ones write checkpoints, summary.csv of what is done is written, exit 130 within
    seconds (not after every queued run); the same command then resumes.  Also for a sweep that
    inherits SIGINT ignored, as a background job of a non-interactive shell (``nohup ... &``) does:
    it used to go on (and a worker hit outside its run's loop died of the signal and broke the pool)."""
    import os
    import signal
    import subprocess
    import sys
    import time
    out = tmp_path / "s"
    argv = [sys.executable, "-m", "refsim.cli", "sweep", "--method", "pd", "--concentrations", "0", "--seeds", "4",
            "--particles", "400", "--steps", "400000", "--workers", "2", "--out", str(out)]

    def ignore_sigint():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    p = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, start_new_session=True,
                         preexec_fn=ignore_sigint if inherited == "ignored" else None)
    deadline = time.monotonic() + 60
    while len(list(out.glob("runs/*"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(3.0)
    t0 = time.monotonic()
    os.killpg(p.pid, signal.SIGINT)
    try:
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    assert time.monotonic() - t0 < 20
    assert (out / "summary.csv").exists() and "interrupted" in err
    assert "BrokenProcessPool" not in err
    assert len(list(out.glob("runs/*/checkpoint.npz"))) >= 2
    assert not list(out.glob("runs/*/result.json"))


def test_numpy_integers_are_integers_and_booleans_are_not_numbers():
    """seed=np.int64(3) was refused while np.float64(3.0) was accepted."""
    assert refsim.make_scene(method="analytic", seed=np.int64(3)).seed == 3
    assert type(refsim.make_scene(method="analytic", n_particles=np.int32(900)).n_particles) is int
    for bad in (np.float64(2.5), np.bool_(True), True, "3"):
        with pytest.raises(refsim.SceneError, match="seed"):
            refsim.make_scene(method="analytic", seed=bad)


# ------------------------------------------------------------------ output targets checked before the work
@pytest.mark.parametrize("case", ["json-folder", "json-under-file", "wp-out-file", "reproduce-out-file",
                                  "reproduce-out-under-file", "sweep-out-under-file"])
def test_bench_and_reproduce_targets_are_refused_before_any_work(tmp_path, capsys, monkeypatch, case):
    """`bench --json DIR`, `bench --work-precision --out FILE`, `reproduce --out FILE`: exit 2 and one
    line naming the flag, before the benchmark or the sweep starts (they ran, then a traceback lost them)."""
    from refsim.cli import bench as cli_bench, reproduce as cli_reproduce

    def work(*a, **k):
        raise AssertionError("the work started")
    for mod, name in ((cli_bench, "throughput"), (cli_bench, "work_precision"), (cli_reproduce, "reproduce")):
        monkeypatch.setattr(mod, name, work)
    (tmp_path / "file").write_text("x")
    (tmp_path / "folder").mkdir()
    argv, flag = {
        "json-folder": (["bench", "--quick", "--methods", "pd", "--json", str(tmp_path / "folder")], "--json"),
        "json-under-file": (["bench", "--quick", "--methods", "pd", "--json", str(tmp_path / "file" / "b.json")], "--json"),
        "wp-out-file": (["bench", "--quick", "--methods", "pd", "--work-precision", "--out", str(tmp_path / "file")], "--out"),
        "reproduce-out-file": (["reproduce", "fig4", "--out", str(tmp_path / "file")], "--out"),
        "reproduce-out-under-file": (["reproduce", "fig4", "--out", str(tmp_path / "file" / "d")], "--out"),
        "sweep-out-under-file": (["sweep", "--method", "analytic", "--concentrations", "0", "--seeds", "1",
                                  "--out", str(tmp_path / "file" / "s")], "out"),
    }[case]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"refsim: error: {flag} = "), err
    assert (tmp_path / "file").read_text() == "x" and not any((tmp_path / "folder").iterdir())


# ------------------------------------------------------------------ one run per folder, one commit per result
def test_two_runs_into_one_folder_at_once_the_second_is_refused(tmp_path, capsys):
    """A second `refsim run` (or `--resume`) into the --out of a running one is refused, exit 2, naming the
    folder and the pid holding its lock; both exited 0 before and one result was silently lost."""
    import signal
    import subprocess
    import sys
    import time
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "refsim.cli", "run", "--method", "pd", "--particles", "400",
                          "--steps", "1000000", "--quiet", "--checkpoint-every", "50", "--out", str(out)],
                         stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (out / "checkpoint.npz").exists() and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.1)
        assert (out / ".lock").read_text().split() == [str(p.pid)]
        assert main(["run", "--method", "pd", "--particles", "400", "--steps", "1000000", "--quiet",
                     "--out", str(out)]) == 2
        assert main(["run", "--resume", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 2 and all(str(out) in e and f"process {p.pid}" in e and "no other" in e for e in err)
    finally:
        p.send_signal(signal.SIGTERM)
        p.communicate(timeout=60)
    assert p.returncode == 130 and not (out / ".lock").exists()


def test_a_lock_left_by_a_dead_process_is_taken_over(tmp_path):
    import subprocess
    import sys
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    out = tmp_path / "run"
    out.mkdir()
    (out / ".lock").write_text(dead.stdout)          # as left by a run killed with kill -9
    assert _run(out) == 0 and (out / "result.json").exists() and not (out / ".lock").exists()


def test_a_kill_between_the_two_writes_of_a_result_never_mixes_two_scenes(tmp_path, monkeypatch):
    """result.json is written last and holds the SHA-256 of the arrays.npz written with it: after a kill
    between the two writes of an --overwrite, the old scene's result.json beside the new scene's arrays
    is refused by Result.load (and so is not done for a sweep), never read as one result."""
    from refsim import result as result_module
    from refsim.sweep import load_done
    out = tmp_path / "run"
    old = refsim.run(method="analytic", concentration=0.1, out=out)
    assert refsim.Result.load(out).mu_eff == old.mu_eff

    def killed(path, obj):
        raise KeyboardInterrupt("killed between the two writes")
    monkeypatch.setattr(result_module, "atomic_write_json", killed)
    with pytest.raises(KeyboardInterrupt):
        refsim.run(method="analytic", concentration=0.3, out=out, overwrite=True)
    monkeypatch.undo()
    with pytest.raises(refsim.SceneError, match="arrays.npz"):
        refsim.Result.load(out)
    assert load_done(out, old.scene) is None
    assert main(["plot", str(out)]) == 2
    assert _run(out, "--concentration", "0.3", "--overwrite") == 0 and refsim.Result.load(out).concentration == 0.3


def test_results_without_the_arrays_digest_still_load(tmp_path):
    """result.json files of an older refsim (committed under studies/) have no digest: read as before."""
    import json
    import pathlib
    studies = sorted(pathlib.Path(__file__).resolve().parents[1].glob("studies/**/result.json"))
    assert studies and refsim.Result.load(studies[0]).mu_eff > 0
    out = tmp_path / "run"
    refsim.run(method="analytic", out=out)
    d = json.loads((out / "result.json").read_text())
    assert len(d.pop("arrays_sha256")) == 64
    (out / "result.json").write_text(json.dumps(d))
    assert refsim.Result.load(out).mu_eff > 0


# ------------------------------------------------------------------ bounded resources
def test_many_explicit_disks_are_refused_early_and_cheaply():
    """20 000 explicit disks allocated an N_p x N_p array (5.96 GiB) and died in MemoryError; now the
    list length is checked in validate against what fits, before any disk is read."""
    import tracemalloc
    disks = [[0.5, 0.5]] * 20000
    tracemalloc.start()
    try:
        with pytest.raises(refsim.SceneError, match="at most 115 disks"):
            refsim.make_scene(method="pd", proppant=disks)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 5e6


def test_the_overlap_check_of_explicit_disks_is_neighbour_based():
    """build_channel's check for overlapping explicit disks holds memory of order N_p, not N_p^2: 3000 disks
    (where the N_p x N_p arrays took ~300 MB), one overlapping pair, named in the message."""
    import tracemalloc
    from refsim.channel import build_channel
    w = 20.0
    xs, ys = np.meshgrid(np.arange(60) * w / 60, 0.5 + np.arange(50) * 19.0 / 50)
    centres = np.column_stack([xs.ravel(), ys.ravel()])
    centres[-1] = centres[0] + [0.01, 0.0]
    tracemalloc.start()
    try:
        with pytest.raises(refsim.SceneError, match="non-overlapping") as exc:
            build_channel(n_particles=400, concentration=0.0, spacing=1.0, member_spacing=0.02, mass=1.0,
                          rng=np.random.default_rng(0), radius_ratio=0.002, proppant=centres)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 30e6, peak
    assert len(exc.value.value) == 2 and len(str(exc.value)) < 300


def test_profile_snapshots_are_bounded_and_result_json_stays_small(tmp_path):
    """--profile-every 1 at 1000 layers wrote a 77 MB result.json (894 MB peak): snapshots x layers is
    capped (MAX_SNAPSHOT_VALUES), refused before the first step; at the cap result.json is under 4 MB."""
    import os
    kw = dict(method="pd", n_particles=400, profile_every=1, n_layers=1000)
    with pytest.raises(refsim.SceneError, match="profile_every >= 3"):
        refsim.run(**kw, steps=300, out=tmp_path / "big", progress=lambda run: pytest.fail("a step was run"))
    assert not (tmp_path / "big" / "result.json").exists()
    res = refsim.run(**kw, steps=100, out=tmp_path / "cap")      # 100 x 1000 = MAX_SNAPSHOT_VALUES
    assert len(res.snapshots) == 100
    assert os.path.getsize(tmp_path / "cap" / "result.json") < 4e6


def test_a_sweep_run_folder_replaced_by_a_file_or_a_link_is_refused_with_what_to_delete(tmp_path, capsys):
    """A file or a symbolic link in place of runs/<key> failed that run on every re-run (exit 3, forever):
    now exit 2 before any work, saying which path to delete; the link's target is never touched."""
    import shutil
    out = tmp_path / "s"
    argv = ["sweep", "--method", "analytic", "--concentrations", "0,0.1", "--seeds", "1", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    run = sorted((out / "runs").iterdir())[1]
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "data.txt").write_text("keep")
    for replace in ("file", "link"):
        shutil.rmtree(run) if run.is_dir() and not run.is_symlink() else run.unlink()
        if replace == "file":
            run.write_text("not a run")
        else:
            run.symlink_to(precious)
        capsys.readouterr()
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"rm {run}" in err and ("file" in err if replace == "file" else "link" in err)
        assert (precious / "data.txt").read_text() == "keep" and sorted(p.name for p in precious.iterdir()) == ["data.txt"]
    run.unlink()
    assert main(argv) == 0 and refsim.Result.load(run).mu_eff > 0


# ------------------------------------------------------------------ the Python API: types before any work
def test_api_arguments_of_the_wrong_type_fail_before_any_step(tmp_path, monkeypatch):
    """out=123, progress=5, checkpoint_every='x' raised TypeError once the run was under way (or from
    pathlib): now a SceneError naming the argument before any step (run_method is never reached)."""
    from refsim import runner

    def work(*a, **k):
        raise AssertionError("the run started")
    monkeypatch.setattr(runner, "run_method", work)
    monkeypatch.setattr(runner, "resume", work)
    for kw, field in ((dict(out=123), "out"), (dict(progress=5), "progress"),
                      (dict(checkpoint_every="x"), "checkpoint_every"),
                      (dict(out=tmp_path / "o", progress="yes"), "progress")):
        with pytest.raises(refsim.SceneError, match=field):
            refsim.run(method="pd", n_particles=400, steps=10, **kw)
    assert not (tmp_path / "o").exists()
    for kw, field in ((dict(out=7), "resume"), (dict(out=tmp_path, progress=5), "progress")):
        with pytest.raises(refsim.SceneError, match=field):
            refsim.resume(**kw)


@pytest.mark.parametrize("seeds", [2.0, np.float64(2.0), "2", True])
def test_a_float_is_not_a_number_of_seeds(tmp_path, seeds):
    """sweep(seeds=2.0) ran the one seed 2; a count of seeds is an int (a list gives explicit seeds)."""
    from refsim.sweep import define_sweep, sweep
    with pytest.raises(refsim.SceneError, match="seeds"):
        define_sweep("analytic", [0.0], seeds)
    with pytest.raises(refsim.SceneError, match="seeds"):
        sweep("analytic", [0.0], seeds, out=tmp_path / "s", progress=False)
    assert not (tmp_path / "s").exists()
    assert define_sweep("analytic", [0.0], np.int64(2))["seeds"] == [0, 1]
    assert define_sweep("analytic", [0.0], [2.0])["seeds"] == [2]


def test_strings_are_not_disk_coordinates_and_the_analytic_method_does_not_ignore_disks():
    """proppant=["12", "34"] was read as [(1, 2), (3, 4)]; the analytic method ignored explicit disks
    and reported c = 0."""
    for bad in (["12", "34"], [["1", "2"]], [[b"1", 2.0]], "12"):
        with pytest.raises(refsim.SceneError, match="proppant"):
            refsim.make_scene(method="pd", proppant=bad)
    assert refsim.make_scene(method="pd", proppant=[[1, 2], np.array([3.0, 4.0])]).proppant == ((1.0, 2.0), (3.0, 4.0))
    with pytest.raises(refsim.SceneError, match="proppant.*analytic"):
        refsim.run(method="analytic", proppant=[[10.0, 10.0]])
