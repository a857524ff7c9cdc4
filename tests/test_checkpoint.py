"""Checkpoints are data, never code (issue 15, section 1).

* a crafted run folder cannot run code on ``refsim run --resume`` or in a sweep: neither a pickle
  (where the old ``checkpoint.pkl`` was read, or under the new name) nor an ``.npz`` carrying an
  object array, nor a manifest naming classes or modules; each payload below *does* run (it creates
  a file in ``tmp_path``) when given to a pickle loader, which the control asserts;
* a damaged (empty, truncated, junk, bit-flipped), foreign (another scene, another format version)
  or mismatched checkpoint is refused with one line and exit code 2;
* resuming is bit-identical with an uninterrupted run (PD with proppant, SPH with proppant, an
  adaptive run, a third-party plugin), every piece of state is restored (the state tree of the
  resumed run equals the saved one), and a kill inside a checkpoint write leaves the old
  checkpoint, whose resume removes the stray temporary file;
* an edited SPH equilibration cache entry is detected and recomputed; the cache is bounded.
"""
from __future__ import annotations

import io
import json
import os
import pickle
import random
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from refsim.runner import run_method

import refsim
import toys
from refsim import checkpoint as C
from refsim import cli, runner
from refsim.registry import get_method
from refsim.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]
TIMING = {"wall_seconds", "cpu_seconds", "particle_steps_per_second"}
EQ_RUN_DEPENDENT = {"eq_cpu_seconds", "eq_from_cache", "eq_cache_file"}

PD = dict(method="pd", concentration=0.1, n_particles=1600, seed=3, steps=400)
SPH = dict(method="sph", concentration=0.1, n_particles=400, radius_ratio=0.1, seed=2, steps=400,
           profile_every=50)


@pytest.fixture(scope="module")
def shared_cache(tmp_path_factory):
    """One SPH equilibration cache for the module (each N = 400 equilibration takes ~1 s)."""
    d = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("REFSIM_CACHE", str(d))
        yield d


@pytest.fixture
def cache(shared_cache, monkeypatch):
    monkeypatch.setenv("REFSIM_CACHE", str(shared_cache))
    return shared_cache


# ----------------------------------------------------------------------------- helpers
class Touch:
    """A pickle payload: unpickling it calls ``open(path, "w")``, i.e. creates ``path``."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def payload(path) -> bytes:
    return pickle.dumps(Touch(path))


def comparable(res) -> dict:
    """The result as saved (non-finite numbers as None), without timings and cache bookkeeping."""
    from refsim.storage import _clean, _default
    d = {k: v for k, v in res.to_dict().items() if k not in TIMING}
    d["parameters"] = {k: v for k, v in d["parameters"].items() if k not in EQ_RUN_DEPENDENT}
    return _clean(json.loads(json.dumps(d, default=_default)))


def assert_same(a, b):
    assert comparable(a) == comparable(b)
    assert set(a.series) == set(b.series)
    for k in a.series:
        np.testing.assert_array_equal(a.series[k], b.series[k])


def resume_cli(folder, capsys):
    rc = cli.main(["run", "--resume", str(folder), "--quiet"])
    err = capsys.readouterr().err
    return rc, err


def one_line_error(rc, err):
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("refsim: error:"), err
    assert "Traceback" not in err
    return lines[0]


def interrupted(kw, out, at_chunk=2, checkpoint_every=100, monkeypatch=None, method=None):
    """A run of ``kw`` (fields, or a Scene with ``method``) stopped by a crash at its
    ``at_chunk + 1``-th chunk, its checkpoints in ``out``."""
    sc = refsim.make_scene(**kw) if isinstance(kw, dict) else kw
    run = runner.start_run(method or get_method(sc.method), sc)
    calls = {"n": 0}
    orig = Simulation.run

    def crashing(self, n, *a, **k):
        calls["n"] += 1
        if calls["n"] == at_chunk + 1:
            raise KeyboardInterrupt("simulated crash")
        return orig(self, n, *a, **k)

    monkeypatch.setattr(Simulation, "run", crashing)
    with pytest.raises(KeyboardInterrupt):
        run.advance(checkpoint_dir=out, checkpoint_every=checkpoint_every)
    monkeypatch.setattr(Simulation, "run", orig)
    assert (out / runner.CHECKPOINT).exists()
    return run


def saved_checkpoint(tmp_path, kw=PD, steps=100) -> Path:
    """A folder holding a genuine checkpoint of ``kw`` after ``steps`` steps."""
    sc = refsim.make_scene(**kw)
    run = runner.start_run(get_method(sc.method), sc)
    run.sim.run(steps)
    out = tmp_path / "run"
    run.save_checkpoint(out)
    return out


def rewrite(path, edit):
    """Rewrite checkpoint ``path`` after ``edit(meta, arrays)``, with a *valid* digest (a deliberate
    forgery, not damage)."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays.pop(C.META).tobytes().decode())
    meta.pop("digest")
    edit(meta, arrays)
    meta["arrays"] = {k: {"dtype": a.dtype.str, "shape": list(a.shape)} for k, a in arrays.items()}
    meta["digest"] = C._digest(meta, arrays)
    text = json.dumps(meta).encode()
    np.savez(path, **{C.META: np.frombuffer(text, np.uint8)}, **arrays)


def tree_of(run):
    w = C._Writer()
    return json.dumps(w.encode(run, "run")), w.arrays


# ============================================================================= code execution
def test_a_pickle_where_the_old_checkpoint_was_read_runs_no_code(tmp_path, capsys):
    control, marker = tmp_path / "control", tmp_path / "pwned"
    pickle.loads(payload(control))                 # the payload is live: a pickle loader runs it
    assert control.exists()
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / runner.LEGACY_CHECKPOINT).write_bytes(payload(marker))
    line = one_line_error(*resume_cli(folder, capsys))
    assert "pickle" in line and "no longer loads" in line
    # the same bytes under the new name
    (folder / runner.CHECKPOINT).write_bytes(payload(marker))
    line = one_line_error(*resume_cli(folder, capsys))
    assert "not a refsim checkpoint" in line
    assert not marker.exists()


def test_an_object_array_in_the_npz_runs_no_code(tmp_path, capsys):
    control, marker = tmp_path / "control", tmp_path / "pwned"
    out = saved_checkpoint(tmp_path)
    ck = out / runner.CHECKPOINT
    with np.load(ck, allow_pickle=False) as z:
        good = {k: z[k] for k in z.files}
    crafted = tmp_path / "crafted.npz"
    np.savez(crafted, a0=np.array([Touch(control)], dtype=object))
    with np.load(crafted, allow_pickle=True) as z:    # the payload is live with allow_pickle=True
        z["a0"]
    assert control.exists()
    # (1) an object array in place of a declared array, (2) in place of the manifest,
    # (3) declared as such in a manifest with a valid digest
    cases = [{**good, "a0": np.array([Touch(marker)], dtype=object)},
             {**good, C.META: np.array([Touch(marker)], dtype=object)}]
    for arrays in cases:
        np.savez(ck, **arrays)
        line = one_line_error(*resume_cli(out, capsys))
        assert "object arrays are refused" in line
    # (3) declared as an object array in the manifest
    meta = json.loads(good[C.META].tobytes().decode())
    meta["arrays"]["a0"] = {"dtype": "|O", "shape": [1]}
    np.savez(ck, **{**good, C.META: np.frombuffer(json.dumps(meta).encode(), np.uint8),
                    "a0": np.array([Touch(marker)], dtype=object)})
    assert "object arrays are refused" in one_line_error(*resume_cli(out, capsys))
    # (4) an undeclared extra member holding one
    np.savez(ck, **good)
    raw = io.BytesIO()
    np.lib.format.write_array(raw, np.array([Touch(marker)], dtype=object), allow_pickle=True)
    with zipfile.ZipFile(ck, "a") as zf:
        zf.writestr("a999.npy", raw.getvalue())
    assert "not those of its manifest" in one_line_error(*resume_cli(out, capsys))
    assert not marker.exists()


def test_a_manifest_naming_code_imports_and_runs_nothing(tmp_path, capsys):
    """Class, module and function names in the file are compared with the fresh build, never
    imported or called (``antigravity`` would open a web browser on import)."""
    out = saved_checkpoint(tmp_path)
    ck = out / runner.CHECKPOINT

    def forge(kind):
        def edit(meta, arrays):
            tree = meta["tree"]
            if kind == "object":
                tree["object"] = "antigravity.Fly"
            elif kind == "code":
                tree["state"][2][1]["state"][0][1] = {"code": "antigravity.geohash"}
            else:
                tree["state"][2][1] = {"method": "system", "self": {"code": "os"}}
        return edit

    for kind in ("object", "code", "method"):
        saved_checkpoint(tmp_path)
        rewrite(ck, forge(kind))
        line = one_line_error(*resume_cli(out, capsys))
        assert "does not match the run its scene builds" in line
    assert "antigravity" not in sys.modules


def test_a_crafted_checkpoint_in_a_sweep_runs_no_code_and_the_run_is_redone(tmp_path):
    from refsim import sweep as sw
    kw = dict(method="pd", concentration=0.0, n_particles=400, seed=1, body_force=None, steps=30)
    marker = tmp_path / "pwned"
    whole = sw.run_one(kw, str(tmp_path / "whole"))
    for name, data in ((runner.LEGACY_CHECKPOINT, payload(marker)), (runner.CHECKPOINT, payload(marker))):
        folder = tmp_path / name
        folder.mkdir()
        (folder / name).write_bytes(data)
        res = sw.run_one(kw, str(folder))
        assert res.steps == 30 and res.v_av == whole.v_av
        assert not (folder / name).exists()
    assert not marker.exists()


def test_a_folder_with_an_old_pickle_is_refused_as_out(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / runner.LEGACY_CHECKPOINT).write_bytes(payload(tmp_path / "pwned"))
    rc = cli.main(["run", "--method", "analytic", "--out", str(out), "--quiet"])
    one_line_error(rc, capsys.readouterr().err)
    assert not (tmp_path / "pwned").exists()


# ============================================================================= damaged and foreign
@pytest.mark.parametrize("damage", ["empty", "junk", "truncated", "half", "flipped", "no-manifest", "missing"])
def test_a_damaged_checkpoint_is_one_line_and_exit_2(tmp_path, capsys, damage):
    out = saved_checkpoint(tmp_path)
    ck = out / runner.CHECKPOINT
    data = ck.read_bytes()
    if damage == "empty":
        ck.write_bytes(b"")
    elif damage == "junk":
        ck.write_bytes(random.Random(1).randbytes(4096))
    elif damage == "truncated":
        ck.write_bytes(data[:-100])
    elif damage == "half":
        ck.write_bytes(data[: len(data) // 2])
    elif damage == "flipped":             # one bit of array data: the zip CRC or the digest sees it
        b = bytearray(data)
        b[len(b) // 3] ^= 0x10
        ck.write_bytes(bytes(b))
    elif damage == "no-manifest":
        with np.load(ck, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files if k != C.META}
        np.savez(ck, **arrays)
    else:
        ck.unlink()
    line = one_line_error(*resume_cli(out, capsys))
    assert "checkpoint" in line


def test_a_subprocess_resume_of_junk_exits_2_without_traceback(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / runner.CHECKPOINT).write_bytes(b"PK\x03\x04" + b"\0" * 64)
    p = subprocess.run([sys.executable, "-m", "refsim.cli", "run", "--resume", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().count("\n") == 0 and p.stderr.startswith("refsim: error: checkpoint")


def test_an_edited_checkpoint_fails_its_content_hash(tmp_path, capsys):
    out = saved_checkpoint(tmp_path)
    ck = out / runner.CHECKPOINT
    with np.load(ck, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["a0"] = arrays["a0"] + 1e-9 if arrays["a0"].dtype.kind == "f" else arrays["a0"]
    meta = json.loads(arrays[C.META].tobytes().decode())
    meta["info"]["step"] = 5                  # an edit of the manifest alone
    arrays[C.META] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    np.savez(ck, **arrays)
    line = one_line_error(*resume_cli(out, capsys))
    assert "content hash mismatch" in line


def test_a_checkpoint_of_another_scene_is_refused(tmp_path, capsys):
    out = saved_checkpoint(tmp_path)
    ck = out / runner.CHECKPOINT
    good = ck.read_bytes()

    # the scene edited without its hash
    def other_seed(meta, arrays):
        meta["scene"]["seed"] = 4
    rewrite(ck, other_seed)
    assert "scene hash" in one_line_error(*resume_cli(out, capsys))

    # the scene and its hash edited consistently: the state was saved for another scene
    def other_scene(meta, arrays):
        meta["scene"]["seed"] = 4
        meta["scene_hash"] = C.scene_hash(meta["scene"])
    ck.write_bytes(good)
    rewrite(ck, other_scene)
    assert "saved for another scene" in one_line_error(*resume_cli(out, capsys))

    # another N (hash consistent, state and scene node forged too): shapes differ from the build
    def other_n(meta, arrays):
        meta["scene"]["n_particles"] = 2500
        meta["scene_hash"] = C.scene_hash(meta["scene"])
        meta["tree"]["state"][1][1]["scene"] = meta["scene_hash"]
    ck.write_bytes(good)
    rewrite(ck, other_n)
    line = one_line_error(*resume_cli(out, capsys))
    assert "does not match" in line or "where the scene builds" in line

    # a caller (e.g. a sweep) expecting another scene
    ck.write_bytes(good)
    with pytest.raises(C.CheckpointError, match="another scene"):
        runner.load_checkpoint(out, scene=refsim.make_scene(**{**PD, "seed": 4}))
    # a folder whose result.json is of another scene than its checkpoint
    refsim.run(method="analytic", out=tmp_path / "other")
    (out / "result.json").write_bytes((tmp_path / "other" / "result.json").read_bytes())
    assert "another scene than the result.json" in one_line_error(*resume_cli(out, capsys))


def test_another_format_version_is_refused(tmp_path, capsys):
    out = saved_checkpoint(tmp_path)

    def future(meta, arrays):
        meta["version"] = C.FORMAT_VERSION + 1
    rewrite(out / runner.CHECKPOINT, future)
    line = one_line_error(*resume_cli(out, capsys))
    assert f"format version {C.FORMAT_VERSION + 1}" in line and f"reads versions {', '.join(map(str, C.READ_VERSIONS))}" in line


def test_a_checkpoint_error_survives_a_process_pool():
    e = pickle.loads(pickle.dumps(C.CheckpointError("DIR/checkpoint.npz", "why")))
    assert isinstance(e, refsim.SceneError) and str(e) == "checkpoint DIR/checkpoint.npz: why"


# ============================================================================= bit-identical resume
def test_pd_with_proppant_resumes_bit_identically(tmp_path, monkeypatch):
    whole = refsim.run(**PD)
    out = tmp_path / "run"
    interrupted(PD, out, at_chunk=1, monkeypatch=monkeypatch)
    back = runner.load_checkpoint(out)
    assert back.sim.step_count == 200 and back.sim.bodies.n > 0
    res = runner.resume_run(back, out=out)
    assert_same(res, whole)
    assert not (out / runner.CHECKPOINT).exists() and (out / "result.json").exists()


def test_sph_with_proppant_resumes_bit_identically_twice(tmp_path, monkeypatch, cache):
    whole = refsim.run(**SPH)
    assert whole.n_proppant > 0 and whole.snapshots
    out = tmp_path / "run"
    interrupted(SPH, out, at_chunk=1, monkeypatch=monkeypatch)
    back = runner.load_checkpoint(out)
    assert back.sim.step_count == 200
    # a second interruption of the resumed run (at step 300), then its resume
    orig = Simulation.run

    def stop_at_300(self, n, *a, **k):
        if self.step_count >= 300:
            raise KeyboardInterrupt("simulated crash")
        return orig(self, min(n, 100), *a, **k)
    monkeypatch.setattr(Simulation, "run", stop_at_300)
    with pytest.raises(KeyboardInterrupt):
        back.advance(checkpoint_dir=out, checkpoint_every=50)
    monkeypatch.setattr(Simulation, "run", orig)
    again = runner.load_checkpoint(out)
    assert again.sim.step_count == 300
    assert_same(runner.resume_run(again, out=out), whole)


def test_every_piece_of_state_is_restored(tmp_path, cache):
    """The state tree of a loaded run equals the saved run's, value for value (PD and SPH)."""
    for kw in (PD, SPH):
        sc = refsim.make_scene(**kw)
        run = runner.start_run(get_method(sc.method), sc)
        run.sim.run(137)                   # not at a watch step: the last good state is older
        run.save_checkpoint(tmp_path / sc.method)
        tree, arrays = tree_of(run)
        back = runner.load_checkpoint(tmp_path / sc.method)
        tree2, arrays2 = tree_of(back)
        assert tree2 == tree
        assert arrays.keys() == arrays2.keys()
        for k in arrays:
            assert arrays[k].dtype == arrays2[k].dtype
            np.testing.assert_array_equal(arrays[k], arrays2[k])
        if getattr(back.sim.forces[0], "bodies", None) is not None:     # SPH: shared objects stay shared
            assert back.sim.forces[0].bodies is back.sim.bodies
        assert back.sim._last_good["step"] == 130
        assert back.sim.nlist.pairs is not None
        np.testing.assert_array_equal(back.sim.nlist.pairs.i, run.sim.nlist.pairs.i)


class Toy(toys.Toy):
    """The toy channel of tests/toys.py with a short start-up (``min_time``), so that the adaptive
    stopping rule is checked from early on."""
    info_extra = {"min_time": 2.0}


def test_an_adaptive_run_resumes_bit_identically(tmp_path, monkeypatch):
    sc = refsim.validate(refsim.Scene(method="toy", concentration=0.0, n_particles=400, seed=3,
                                      until_steady=True, rtol=0.5, max_time=20.0))
    whole = run_method(Toy(), sc)
    assert whole.stopped_because.startswith("steady state")
    out = tmp_path / "run"
    run = interrupted(sc, out, at_chunk=2, checkpoint_every=1, monkeypatch=monkeypatch, method=Toy())
    stopped_at = run.sim.step_count
    assert 0 < stopped_at < whole.steps and run.adaptive and stopped_at >= run.min_steps
    res = runner.resume(out, method=Toy())
    assert_same(res, whole)


def test_the_pair_lists_caches_are_not_saved_and_resume_stays_identical(tmp_path, cache):
    """The per-list arrays force models keep on the pair list (the SPH force's index sets and
    kernel values, the incidence products) are not in a checkpoint (a pair list is saved as its
    i, j and wrap set); they are rebuilt on first use and the result does not change."""
    whole = refsim.run(**SPH)
    out = saved_checkpoint(tmp_path / "lean", SPH, steps=200)
    back = runner.load_checkpoint(out)
    assert not {"_caches", "_sums"} & set(back.sim.nlist.pairs.__dict__)
    assert_same(runner.resume_run(back, out=out), whole)


def test_a_cache_declared_transient_is_not_saved(tmp_path, monkeypatch, cache):
    """``checkpoint_transient`` (docs/plugins.md): a force model's pure cache named there is left out
    of the file and is ``None`` after a resume."""
    from refsim_sph.force import SPHForce
    sc = refsim.make_scene(**SPH)
    run = runner.start_run(get_method("sph"), sc)
    run.sim.run(20)
    run.sim.forces[0].scratch = np.ones(200_000)
    run.save_checkpoint(tmp_path / "full")
    monkeypatch.setattr(SPHForce, "checkpoint_transient", ("scratch",), raising=False)
    run.save_checkpoint(tmp_path / "lean")
    full, lean = (tmp_path / d / runner.CHECKPOINT for d in ("full", "lean"))
    assert lean.stat().st_size < full.stat().st_size - 1_000_000      # 1.6 MB of float64 left out
    assert getattr(runner.load_checkpoint(tmp_path / "lean").sim.forces[0], "scratch", None) is None



def test_a_checkpoint_from_before_an_added_attribute_resumes(tmp_path, monkeypatch):
    """``checkpoint_added``: a Run saved before it recorded its CPU time (a checkpoint without
    ``cpu_seconds``, as every study run of earlier sessions) still resumes, bit-identically, its CPU
    time counted from the resume; a checkpoint lacking any other attribute is still refused."""
    sc = refsim.validate(refsim.Scene(method="toy", concentration=0.0, n_particles=400, seed=3,
                                      until_steady=True, rtol=0.5, max_time=20.0))
    whole = run_method(Toy(), sc)
    assert whole.cpu_seconds > 0
    out = tmp_path / "run"
    interrupted(sc, out, at_chunk=2, checkpoint_every=1, monkeypatch=monkeypatch, method=Toy())
    ck = out / runner.CHECKPOINT

    def drop(name):
        def edit(meta, arrays):
            tree = meta["tree"]
            assert tree["object"] == "refsim.runner.Run"
            tree["state"] = [kv for kv in tree["state"] if kv[0] != name]
        return edit
    rewrite(ck, drop("cpu_seconds"))
    assert runner.load_checkpoint(out, method=Toy()).cpu_seconds == 0.0     # the fresh build's value
    res = runner.resume(out, method=Toy())
    assert_same(res, whole)
    assert res.cpu_seconds > 0
    interrupted(sc, out, at_chunk=2, checkpoint_every=1, monkeypatch=monkeypatch, method=Toy())
    rewrite(ck, drop("wall_seconds"))
    with pytest.raises(refsim.SceneError, match="lacks attribute"):
        runner.resume(out, method=Toy())

def test_a_third_party_plugin_resumes_bit_identically(tmp_path):
    plugin_dir = ROOT / "tutorials" / "refsim-dpd"
    sys.path.insert(0, str(plugin_dir))
    try:
        import refsim_dpd
        from refsim import registry
        ours = not registry.get_plugin_manager().is_registered(refsim_dpd)
        if ours:
            registry.register(refsim_dpd, name="refsim-dpd (checkpoint test)")
        try:
            kw = dict(method="dpd", n_particles=400, steps=80, seed=5)
            whole = refsim.run(**kw)
            out = saved_checkpoint(tmp_path, kw, steps=35)
            assert_same(runner.resume(out), whole)
        finally:
            if ours:
                registry.unregister(refsim_dpd)
    finally:
        sys.path.remove(str(plugin_dir))


# ============================================================================= atomic writes
def test_a_failed_write_leaves_the_old_checkpoint_and_no_temp_file(tmp_path, monkeypatch):
    out = saved_checkpoint(tmp_path, steps=50)
    before = (out / runner.CHECKPOINT).read_bytes()
    sc = refsim.make_scene(**PD)
    run = runner.start_run(get_method("pd"), sc)
    run.sim.run(60)

    def fail(*a):
        raise OSError("disk full")
    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError):
        run.save_checkpoint(out)
    monkeypatch.undo()
    assert (out / runner.CHECKPOINT).read_bytes() == before
    assert not list(out.glob("*.tmp"))
    assert runner.load_checkpoint(out).sim.step_count == 50


KILLER = r"""
import os, signal, sys
import numpy as np
import refsim
from refsim import runner
from refsim.registry import get_method
out, stage = sys.argv[1], sys.argv[2]
sc = refsim.make_scene(method="pd", concentration=0.1, n_particles=1600, seed=3, steps=400)
run = runner.start_run(get_method("pd"), sc)
run.sim.run(100)
run.save_checkpoint(out)                      # a good checkpoint at step 100
run.sim.run(100)
orig, count = np.lib.format.write_array, [0]
def dying(fp, a, *args, **kw):               # SIGKILL in the middle of the next checkpoint write
    count[0] += 1
    if stage == "members" and count[0] == 4:
        os.kill(os.getpid(), signal.SIGKILL)
    return orig(fp, a, *args, **kw)
np.lib.format.write_array = dying
if stage == "rename":
    os.replace = lambda *a: os.kill(os.getpid(), signal.SIGKILL)
run.save_checkpoint(out)
"""


@pytest.mark.parametrize("stage", ["members", "rename"])
def test_a_kill_inside_a_checkpoint_write_leaves_the_old_one(tmp_path, capsys, stage):
    whole = refsim.run(**PD)
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-c", KILLER, str(out), stage], capture_output=True, timeout=300)
    assert p.returncode == -signal.SIGKILL, p.stderr.decode()
    assert len(list(out.glob(".checkpoint.npz.*.tmp"))) == 1          # the killed write's
    assert C.read(out / runner.CHECKPOINT).info["step"] == 100
    rc = cli.main(["run", "--resume", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert_same(refsim.Result.load(out), whole)
    assert not list(out.glob("*.tmp")) and not (out / runner.CHECKPOINT).exists()


# ============================================================================= SPH equilibration cache
def _build(sc):
    return get_method("sph").build(sc, np.random.default_rng(sc.seed))


def test_an_edited_equilibration_entry_is_detected_and_recomputed(tmp_path, monkeypatch):
    from refsim_sph import equilibrate as eq
    monkeypatch.setenv("REFSIM_CACHE", str(tmp_path / "cache"))
    sc = refsim.make_scene(**{**SPH, "seed": 11})
    first = _build(sc)
    assert first.info.parameters["eq_from_cache"] is False
    entry = Path(first.info.parameters["eq_cache_file"])
    hit = _build(sc)
    assert hit.info.parameters["eq_from_cache"] is True
    np.testing.assert_array_equal(hit.state.x, first.state.x)
    with np.load(entry, allow_pickle=False) as z:
        edited = {k: z[k] for k in z.files}
    edited["x"] = edited["x"].copy()
    edited["x"][10, 0] += 0.05                       # one position moved, the entry otherwise intact
    np.savez(entry, **edited)
    again = _build(sc)
    assert again.info.parameters["eq_from_cache"] is False          # detected: recomputed
    np.testing.assert_array_equal(again.state.x, first.state.x)
    assert again.info.parameters["rho0"] == first.info.parameters["rho0"]
    assert eq.load_entry(entry, entry.stem, first.state.x.shape, first.bodies.n) is not None  # overwritten
    assert _build(sc).info.parameters["eq_from_cache"] is True


def test_a_cache_entry_is_trusted_only_when_verified(tmp_path):
    from refsim_sph import equilibrate as eq
    rng = np.random.default_rng(0)
    key = "0123456789abcdef01234567"
    entry = tmp_path / f"{key}.npz"
    x, pos, ang = rng.random((50, 2)), rng.random((3, 2)), rng.random(3)
    info = {"rho0": 0.97, "eq_steps": 10}
    eq.write_entry(entry, key, x, pos, ang, info)
    got = eq.load_entry(entry, key, (50, 2), 3)
    assert got is not None and np.array_equal(got[0], x) and got[3] == info
    with np.load(entry, allow_pickle=False) as z:
        good = {k: z[k] for k in z.files}
    control, marker = tmp_path / "control", tmp_path / "pwned"
    pickle.loads(payload(control))
    assert control.exists()
    bad = {
        "x moved": dict(good, x=good["x"] + 1e-12),
        "rho0 edited": dict(good, info=np.array(json.dumps({**info, "rho0": 0.98}))),
        "old layout": {k: v for k, v in good.items() if k != "meta"},
        "object array": dict(good, x=np.array([Touch(marker)], dtype=object)),
        "pickle": payload(marker),
        "junk": b"\0junk",
        "empty": b"",
    }
    for what, data in bad.items():
        if isinstance(data, bytes):
            entry.write_bytes(data)
        else:
            np.savez(entry, **data)
        assert eq.load_entry(entry, key, (50, 2), 3) is None, what
    eq.write_entry(entry, key, x, pos, ang, info)
    assert eq.load_entry(entry, "f" * 24, (50, 2), 3) is None          # copied under another key
    assert eq.load_entry(entry, key, (51, 2), 3) is None                # another channel
    assert eq.load_entry(entry, key, (50, 2), 2) is None
    assert not marker.exists()


def test_the_equilibration_cache_is_bounded_lru(tmp_path):
    from refsim_sph import equilibrate as eq
    d = tmp_path / "sph"
    d.mkdir()
    names = [f"{k:024x}.npz" for k in range(6)]
    for k, n in enumerate(names):
        (d / n).write_bytes(b"x" * 1000)
        os.utime(d / n, (1e9 + k, 1e9 + k))          # names[5] most recently used
    (d / "notes.txt").write_text("mine")
    stale = d / f".{names[0]}.abc123.tmp"
    stale.write_bytes(b"partial")
    os.utime(stale, (1e9, 1e9))
    fresh_tmp = d / f".{names[1]}.def456.tmp"
    fresh_tmp.write_bytes(b"being written")
    removed = eq.evict(d, keep=names[0], max_entries=3, max_bytes=10 ** 6)
    left = sorted(p.name for p in d.iterdir())
    assert left == sorted([names[0], names[4], names[5], "notes.txt", fresh_tmp.name])
    assert stale in removed
    eq.evict(d, max_entries=10, max_bytes=2500)      # the byte bound: two entries of 1000 bytes
    assert sorted(p.name for p in d.glob("*.npz")) == sorted([names[4], names[5]])


# ============================================================================= kill and resume (slow)
@pytest.mark.slow
def test_sigkill_of_sph_with_proppant_then_resume_is_bit_identical(tmp_path):
    """SIGKILL at random moments (checkpoints every 20 steps, so some kills land inside a write),
    then ``refsim run --resume``: the result equals the uninterrupted run's, no temp file stays."""
    env = {**os.environ, "REFSIM_CACHE": str(tmp_path / "cache")}
    cmd = [sys.executable, "-m", "refsim.cli", "run", "--method", "sph", "--particles", "1600",
           "--concentration", "0.1", "--seed", "4", "--steps", "1500", "--checkpoint-every", "20", "--quiet"]
    ref = tmp_path / "ref"
    p = subprocess.run(cmd + ["--out", str(ref)], env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    r0 = refsim.Result.load(ref)
    rng = random.Random(2024)
    resumed = 0
    for trial in range(3):
        out = tmp_path / f"killed{trial}"
        proc = subprocess.Popen(cmd + ["--out", str(out)], env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        t0 = time.time()
        while not (out / runner.CHECKPOINT).exists() and proc.poll() is None and time.time() - t0 < 300:
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 1.5))
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        if not (out / "result.json").exists():
            assert (out / runner.CHECKPOINT).exists()
            p = subprocess.run([sys.executable, "-m", "refsim.cli", "run", "--resume", str(out), "--quiet"],
                               env=env, capture_output=True, text=True, timeout=600)
            assert p.returncode == 0, p.stderr
            resumed += 1
        assert_same(refsim.Result.load(out), r0)
        assert not (out / runner.CHECKPOINT).exists()
        assert not [f for f in os.listdir(out) if f.endswith(".tmp")]
    assert resumed >= 1                      # at least one kill landed before the result


# ------------------------------------------------------------------ checkpoints of an older refsim
#: mu_eff and v_av of the uninterrupted runs, by refsim 0.1 (commit 3886b2d, before the runner became
#: a package and the stripe thermostat moved to the core), tests/data/checkpoints_0.1/make.py
OLD_RUNS = {"pd": (2.0195684835072356, 0.20440010000706724), "sph": (0.428518567708928, 0.14001727001186823)}


@pytest.mark.parametrize("method", sorted(OLD_RUNS))
def test_a_checkpoint_written_before_the_house_moved_resumes_to_the_same_numbers(method, tmp_path):
    """A checkpoint written by refsim 0.1 halfway through a 300-step run (N = 1024, c = 0.15, seed 3)
    records its objects by their names then (``refsim.runner.Run``, ``refsim_pd.thermostat.
    StripeBerendsen``): it still resumes, and to the numbers the uninterrupted 0.1 run gave (1e-12:
    the refactoring moved code, not physics; reordered sums only)."""
    import shutil
    src = Path(__file__).parent / "data" / "checkpoints_0.1" / method
    shutil.copytree(src, tmp_path / method)
    res = runner.resume(tmp_path / method)
    mu, v = OLD_RUNS[method]
    assert res.steps == 300
    assert res.mu_eff == pytest.approx(mu, rel=1e-12) and res.v_av == pytest.approx(v, rel=1e-12)
