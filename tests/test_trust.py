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
    """SIGINT/SIGTERM to `refsim run`: a checkpoint at the next chunk boundary (no waiting for the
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
def test_ctrl_c_to_a_sweep_stops_dispatching_checkpoints_and_summarises(tmp_path):
    """Ctrl-C (SIGINT to the process group) of a sweep of long runs: no queued run starts its work,
    the running ones write checkpoints, summary.csv of what is done is written, exit 130 within
    seconds (not after every queued run); the same command then resumes."""
    import os
    import signal
    import subprocess
    import sys
    import time
    out = tmp_path / "s"
    argv = [sys.executable, "-m", "refsim.cli", "sweep", "--method", "pd", "--concentrations", "0", "--seeds", "4",
            "--particles", "400", "--steps", "400000", "--workers", "2", "--out", str(out)]
    p = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 60
    while len(list(out.glob("runs/*"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(3.0)
    t0 = time.monotonic()
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert time.monotonic() - t0 < 20
    assert (out / "summary.csv").exists() and "interrupted" in err
    assert len(list(out.glob("runs/*/checkpoint.npz"))) >= 2
    assert not list(out.glob("runs/*/result.json"))


def test_numpy_integers_are_integers_and_booleans_are_not_numbers():
    """seed=np.int64(3) was refused while np.float64(3.0) was accepted."""
    assert refsim.make_scene(method="analytic", seed=np.int64(3)).seed == 3
    assert type(refsim.make_scene(method="analytic", n_particles=np.int32(900)).n_particles) is int
    for bad in (np.float64(2.5), np.bool_(True), True, "3"):
        with pytest.raises(refsim.SceneError, match="seed"):
            refsim.make_scene(method="analytic", seed=bad)
