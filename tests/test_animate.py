"""Watching a run: the frames a run keeps (``--snapshots-every``, :class:`refsim.observers.Frames`) and
``refsim animate`` (:mod:`refsim.animate`)."""
import json
import subprocess

import numpy as np
import pytest

import refsim
from refsim import animate, cli, runner
from refsim.observers import MAX_FRAMES_MB, Frames
from refsim.state import FLUID

SCENE = dict(method="sph", concentration=0.15, n_particles=400, radius_ratio=0.1, seed=2, steps=120,
             snapshots_every=20)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("animate") / "run"
    refsim.run(**SCENE, out=out)
    return out


def test_a_frame_holds_the_disks_and_a_grid_of_the_fluid_whose_mass_mean_is_the_fluids(tmp_path):
    run = runner.start_run(refsim.registry.get_method("sph"), refsim.make_scene(**SCENE))
    run.advance()
    fr, sim = run.frames, run.sim
    assert fr.count == SCENE["steps"] // SCENE["snapshots_every"]       # after steps 20, 40, ..., 120
    # the last frame is the state now: disks exactly (float32), the fluid grid's count-weighted mean
    # is the fluid's mean velocity (every fluid particle is binned once)
    k = fr.count - 1
    assert fr.time[k] == pytest.approx(sim.time)
    np.testing.assert_allclose(fr.disk_xy[k], sim.bodies.pos, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(fr.disk_omega[k], sim.bodies.omega, rtol=1e-6, atol=1e-9)
    st = sim.state
    fl = st.kind == FLUID
    ix = np.floor(np.mod(st.x[fl, 0], fr.lx) / fr.lx * fr.nx).astype(int).clip(0, fr.nx - 1)
    iy = np.floor(st.x[fl, 1] / fr.w * fr.ny).astype(int).clip(0, fr.ny - 1)
    counts = np.bincount(iy * fr.nx + ix, minlength=fr.nx * fr.ny).reshape(fr.ny, fr.nx)
    mean = (fr.fluid_velocity[k] * counts[..., None]).sum((0, 1)) / counts.sum()
    np.testing.assert_allclose(mean, st.v[fl].mean(0), rtol=1e-5, atol=1e-7)


def test_the_frames_file_is_bound_to_its_result(run_dir):
    meta = json.loads((run_dir / "result.json").read_text())["frames"]
    assert meta["count"] == SCENE["steps"] // SCENE["snapshots_every"] and meta["every"] == 20
    res, frames = animate.load_frames(run_dir)
    assert frames["disk_xy"].dtype == np.float32 and frames["fluid_velocity"].shape[1:] == (32, 32, 2)
    assert np.all(np.diff(frames["time"]) > 0)


def test_frames_beyond_the_cap_are_refused_before_any_work(tmp_path, capsys):
    # 10^6 steps of frames every step would take far more than the cap: exit 2, nothing written
    out = tmp_path / "big"
    rc = cli.main(["run", "--method", "sph", "--concentration", "0.15", "--particles", "900", "--steps", "1000000",
                   "--snapshots-every", "1", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "snapshots_every" in err and f"{MAX_FRAMES_MB:g} MB" in err
    assert not (out / "result.json").exists()
    assert Frames.megabytes(1000, 0, 1.0) == pytest.approx(1000 * (16 + 8 * 32 * 32) / 1e6)


def test_animate_writes_a_gif_of_the_asked_frames_and_a_still(run_dir, tmp_path, capsys):
    Image = pytest.importorskip("PIL.Image", reason="Pillow (matplotlib's dependency) writes the GIF")
    gif = tmp_path / "a.gif"
    assert cli.main(["animate", str(run_dir), "--out", str(gif), "--frames", "4", "--fps", "5", "--field", "ux"]) == 0
    with Image.open(gif) as im:
        assert im.n_frames == 4
    png = tmp_path / "s.png"
    assert cli.main(["animate", str(run_dir), "--still", str(png), "--at", "0", "--field", "vorticity"]) == 0
    with Image.open(png) as im:
        assert im.format == "PNG" and im.size[0] > 300
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]      # no partial file left


@pytest.mark.skipif(animate.ffmpeg_path() is None, reason="no ffmpeg (pip install 'refsim[video]')")
def test_animate_writes_an_mp4_a_player_can_read(run_dir, tmp_path):
    mp4 = tmp_path / "a.mp4"
    assert cli.main(["animate", str(run_dir), "--out", str(mp4), "--fps", "5"]) == 0
    probe = subprocess.run([animate.ffmpeg_path(), "-i", str(mp4)], capture_output=True, text=True)
    assert "Video: h264" in probe.stderr and "yuv420p" in probe.stderr


@pytest.mark.parametrize("args, needle", [
    (["--field", "pressure"], "field"), (["--frames", "0"], "frames"), (["--fps", "1e9"], "fps"),
    (["--out", "x.avi"], ".mp4 or .gif"), (["--at", "3"], "--still")])
def test_bad_animate_options_exit_2_naming_the_option(run_dir, capsys, args, needle):
    assert cli.main(["animate", str(run_dir), *args]) == 2
    assert needle in capsys.readouterr().err


def test_a_run_without_frames_or_with_another_runs_frames_is_refused(run_dir, tmp_path, capsys):
    plain = tmp_path / "plain"
    refsim.run(**{**SCENE, "snapshots_every": None, "steps": 20}, out=plain)
    assert cli.main(["animate", str(plain)]) == 2
    assert "--snapshots-every" in capsys.readouterr().err
    other = tmp_path / "other"
    refsim.run(**{**SCENE, "steps": 40}, out=other)
    (other / "frames.npz").write_bytes((run_dir / "frames.npz").read_bytes())
    assert cli.main(["animate", str(other)]) == 2
    assert "SHA-256" in capsys.readouterr().err
    assert cli.main(["animate", str(tmp_path / "nowhere")]) == 2
