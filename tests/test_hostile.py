"""Run and sweep folders a hostile or careless user cannot turn against refsim (issue 31): nothing
written or deleted outside the named folder, nothing silently wrong with exit 0, nothing read without
bound.  Each test fails on the refsim before issue 31."""
from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import refsim
from refsim import sweep as sw
from refsim.cli import main

SWEEP = ["sweep", "--method", "analytic", "--concentrations", "0,0.1", "--seeds", "2", "--quiet"]


def _sweep(out, *extra):
    return main([*SWEEP, "--out", str(out), *extra])


def _tree(root: Path) -> dict:
    """Every path under ``root`` (links not followed) with its kind and content: a sentinel's hash."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = str(p.relative_to(root))
            if p.is_symlink():
                out[rel] = ("link", os.readlink(p))
            elif p.is_file():
                out[rel] = ("file", p.read_bytes())
            else:
                out[rel] = ("dir",)
    return out


def _sentinel(tmp_path) -> Path:
    s = tmp_path / "precious"
    (s / "analytic_c0_N2500_gdef_s0").mkdir(parents=True)
    (s / "analytic_c0_N2500_gdef_s0" / "thesis.tex").write_text("years of work")
    (s / "notes.txt").write_text("keep")
    return s


def _one_line(err: str) -> bool:
    return err.count("\n") == 1 and "Traceback" not in err


def _cli(*argv, timeout=60, memory=2 << 30):
    """``refsim ARGV`` in a subprocess with a time and an address-space limit (a hang or an unbounded
    read fails the test instead of the machine)."""
    def limit():
        import resource
        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    return subprocess.run([sys.executable, "-m", "refsim.cli", *argv], capture_output=True, text=True,
                          timeout=timeout, preexec_fn=limit)


# ------------------------------------------------------------------ writes and deletes outside the folder
def test_a_sweep_whose_runs_is_a_link_writes_and_deletes_nothing_there(tmp_path, capsys):
    precious = _sentinel(tmp_path)
    before = _tree(precious)
    out = tmp_path / "s"
    assert _sweep(out) == 0
    import shutil
    shutil.rmtree(out / "runs")
    (out / "runs").symlink_to(precious)
    capsys.readouterr()
    assert _sweep(out) == 2
    err = capsys.readouterr().err
    assert _one_line(err) and "runs" in err and "link" in err
    assert _tree(precious) == before
    assert _sweep(out, "--overwrite") == 2 and _tree(precious) == before


def test_plot_does_not_draw_into_a_linked_run_folder_or_runs(tmp_path, capsys):
    import shutil
    out = tmp_path / "s"
    assert _sweep(out) == 0
    run = sorted((out / "runs").iterdir())[0]
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(run, elsewhere)
    shutil.rmtree(run)
    run.symlink_to(elsewhere)
    before = _tree(elsewhere)
    capsys.readouterr()
    assert main(["plot", str(out)]) == 0            # left out, said so, not drawn into
    assert f"left out runs/{run.name}: a symbolic link" in capsys.readouterr().out
    assert _tree(elsewhere) == before
    # the whole runs folder a link: refused before anything is drawn
    shutil.move(str(out / "runs"), str(tmp_path / "runs2"))
    (out / "runs").symlink_to(tmp_path / "runs2")
    before = _tree(tmp_path / "runs2")
    assert main(["plot", str(out)]) == 2
    assert _one_line(capsys.readouterr().err) and _tree(tmp_path / "runs2") == before


def test_run_out_removes_only_the_temporaries_of_its_own_writes(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / ".notes.tmp").write_text("mine")
    (out / ".result.json.abc123.tmp").write_text("half")       # a killed write of refsim's: removed
    assert main(["run", "--method", "analytic", "--quiet", "--no-plot", "--out", str(out)]) == 2
    assert ".notes.tmp" in capsys.readouterr().err
    assert main(["run", "--method", "analytic", "--quiet", "--no-plot", "--overwrite", "--out", str(out)]) == 0
    assert (out / ".notes.tmp").read_text() == "mine" and not (out / ".result.json.abc123.tmp").exists()
    # a link that looks like a temporary is not followed or removed
    target = tmp_path / "target"
    target.write_text("keep")
    (out / ".result.json.abcdefgh.tmp").symlink_to(target)
    assert main(["run", "--method", "analytic", "--quiet", "--no-plot", "--overwrite", "--out", str(out)]) == 0
    assert target.read_text() == "keep" and (out / ".result.json.abcdefgh.tmp").is_symlink()


def test_fit_export_does_not_overwrite_an_unrelated_csv(tmp_path, capsys):
    out = tmp_path / "s"
    assert _sweep(out) == 0
    (tmp_path / "a.csv").write_text("my,spreadsheet\n1,2\n")
    assert main(["fit", str(out), "--export", str(tmp_path / "a.json")]) == 2
    err = capsys.readouterr().err
    assert _one_line(err) and "a.csv" in err
    assert (tmp_path / "a.csv").read_text() == "my,spreadsheet\n1,2\n" and not (tmp_path / "a.json").exists()
    assert main(["fit", str(out), "--export", str(tmp_path / "b.json")]) == 0
    assert main(["fit", str(out), "--export", str(tmp_path / "b.json")]) == 0     # its own CSV: rewritten


def test_an_out_path_through_a_missing_folder_and_dotdot_leaves_no_stray_folder(tmp_path, capsys):
    out = tmp_path / "a" / "rel" / ".." / "x"
    assert main(["run", "--method", "analytic", "--quiet", "--no-plot", "--out", str(out)]) == 2
    assert _one_line(capsys.readouterr().err) and not (tmp_path / "a").exists()


# ------------------------------------------------------------------ unbounded reads and hangs
@pytest.mark.parametrize("name", ["result.json", "arrays.npz"])
@pytest.mark.parametrize("kind", ["fifo", "dev-zero"])
def test_a_fifo_or_a_device_in_a_run_folder_is_refused_at_once(tmp_path, name, kind):
    out = tmp_path / "run"
    assert main(["run", "--method", "analytic", "--quiet", "--no-plot", "--out", str(out)]) == 0
    (out / name).unlink()
    if kind == "fifo":
        os.mkfifo(out / name)
    else:
        (out / name).symlink_to("/dev/zero")
    t0 = time.monotonic()
    p = _cli("plot", str(out))
    assert p.returncode == 2 and _one_line(p.stderr), p.stderr
    assert time.monotonic() - t0 < 30
    p = _cli("run", "--method", "analytic", "--quiet", "--no-plot", "--out", str(out))
    assert p.returncode in (0, 2) and "Traceback" not in p.stderr


def test_a_fifo_as_result_json_in_a_sweep_does_not_hang_fit_or_a_rerun(tmp_path):
    out = tmp_path / "s"
    assert _sweep(out) == 0
    run = sorted((out / "runs").iterdir())[0]
    (run / "result.json").unlink()
    os.mkfifo(run / "result.json")
    p = _cli("fit", str(out))
    assert p.returncode == 0 and "Traceback" not in p.stderr
    p = _cli(*SWEEP, "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert refsim.Result.load(run).mu_eff > 0


def test_an_explicit_seed_list_is_bounded(tmp_path, capsys):
    t0 = time.monotonic()
    with pytest.raises(refsim.SceneError, match="seeds"):
        sw.define_sweep(["analytic"], [0.0], list(range(200_000)))
    with pytest.raises(refsim.SceneError, match="seeds"):         # an endless iterator too
        sw.define_sweep(["analytic"], [0.0], __import__("itertools").count())
    with pytest.raises(refsim.SceneError, match="runs"):
        sw.define_sweep(["analytic"], [round(0.001 * k, 3) for k in range(500)], list(range(500)))
    out = tmp_path / "s"
    assert _sweep(out) == 0
    doc = json.loads((out / "sweep.json").read_text())
    doc["plan"]["seeds"] = list(range(200_000))
    (out / "sweep.json").write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["fit", str(out)]) == 2
    assert _one_line(capsys.readouterr().err) and time.monotonic() - t0 < 20


def _nest(depth):
    return "[" * depth + "]" * depth


def test_deeply_nested_json_is_one_clear_error(tmp_path, capsys):
    out = tmp_path / "s"
    assert _sweep(out) == 0
    good = (out / "sweep.json").read_text()
    (out / "sweep.json").write_text('{"plan": ' + _nest(100_000) + "}")
    assert main(["fit", str(out)]) == 2
    assert _one_line(capsys.readouterr().err)
    (out / "sweep.json").write_text(good)
    run = tmp_path / "run"
    assert main(["run", "--method", "analytic", "--quiet", "--no-plot", "--out", str(run)]) == 0
    (run / "result.json").write_text('{"scene": ' + _nest(100_000) + "}")
    assert main(["plot", str(run)]) == 2
    assert _one_line(capsys.readouterr().err)
    (tmp_path / "c.json").write_text(_nest(100_000))
    import refsim.correlation
    with pytest.raises(refsim.correlation.CorrelationError, match="nested"):
        refsim.correlation.read(tmp_path / "c.json")


def test_duplicate_keys_in_sweep_json_are_refused(tmp_path, capsys):
    out = tmp_path / "s"
    assert _sweep(out) == 0
    text = (out / "sweep.json").read_text()
    (out / "sweep.json").write_text(text.replace('"plan": {', '"plan": {"seeds": [7],', 1))
    capsys.readouterr()
    assert main(["fit", str(out)]) == 2
    err = capsys.readouterr().err
    assert _one_line(err) and "duplicate" in err


# ------------------------------------------------------------------ silently wrong with exit 0
def _result_file(out, c, seed):
    return out / "runs" / sw.run_key("analytic", c, 2500, None, seed) / "result.json"


@pytest.mark.parametrize("bad", [None, "NaN", -0.42, 1e308, 0.0, "edited"])
def test_one_unphysical_seed_is_told_and_the_rest_is_fitted(tmp_path, capsys, bad):
    out = tmp_path / "s"
    assert _sweep(out) == 0
    capsys.readouterr()
    assert main(["fit", str(out), "--export", str(tmp_path / "good.json")]) == 0
    good = json.loads((tmp_path / "good.json").read_text())
    path = _result_file(out, 0.1, 1)
    d = json.loads(path.read_text())
    if bad == "NaN":
        text = path.read_text().replace(f'"mu_eff": {json.dumps(d["mu_eff"])}', '"mu_eff": NaN', 1)
        path.write_text(text)
    else:
        d["mu_eff"] = 1.5 * d["mu_eff"] if bad == "edited" else bad
        path.write_text(json.dumps(d))
    capsys.readouterr()
    assert main(["fit", str(out), "--export", str(tmp_path / "bad.json")]) == 0
    cap = capsys.readouterr()
    assert "left out runs/analytic_c0.1_N2500_gdef_s1" in cap.err and "mu_eff" in cap.err
    doc = json.loads((tmp_path / "bad.json").read_text())
    rv, rv0 = doc["relative_viscosity"][0], good["relative_viscosity"][0]
    point = [p for p in rv["data"] if p["c"] == 0.1][0]
    assert point["runs"] == 1 and math.isclose(rv["model"]["parameters"]["k"], rv0["model"]["parameters"]["k"])


def test_seeds_above_2_53_are_run_as_asked(tmp_path):
    big = 2 ** 53 + 1
    spec = sw.define_sweep(["analytic"], [0.0], [big])
    assert spec["seeds"] == [big]
    with pytest.raises(refsim.SceneError):
        sw.define_sweep(["analytic"], [0.0], [2.0 ** 60])
    out = tmp_path / "s"
    assert main(["sweep", "--method", "analytic", "--concentrations", "0", "--seeds", "1", "--seed-start",
                 str(big), "--quiet", "--out", str(out)]) == 0
    assert [p.name for p in (out / "runs").iterdir()] == [f"analytic_c0_N2500_gdef_s{big}"]


def test_plot_draws_the_runs_not_a_crafted_summary(tmp_path, capsys):
    out = tmp_path / "s"
    assert _sweep(out) == 0
    (out / "summary.csv").write_text("nothing,like,a\nsummary\n")
    capsys.readouterr()
    assert main(["plot", str(out), "--summary-only"]) == 0
    assert (out / "relative_viscosity.png").stat().st_size > 1000


# ------------------------------------------------------------------ cosmetic
def test_suggested_commands_are_shell_quoted(tmp_path, capsys):
    import shlex
    import shutil
    out = tmp_path / "sw q ~"
    assert _sweep(out) == 0
    run = sorted((out / "runs").iterdir())[0]
    shutil.rmtree(run)
    run.write_text("not a run")
    capsys.readouterr()
    assert _sweep(out) == 2
    assert f"rm {shlex.quote(str(run))}" in capsys.readouterr().err


# ------------------------------------------------------------------ a resume that believes its scene
PD_TINY = dict(method="pd", concentration=0.0, n_particles=400, seed=3, steps=200)


def _pd_checkpoint(tmp_path, steps=100) -> Path:
    """``tmp_path/run`` holding the checkpoint of a tiny PD run stopped after ``steps`` steps."""
    from test_checkpoint import saved_checkpoint
    return saved_checkpoint(tmp_path, kw=PD_TINY, steps=steps)


def _edit_attr(suffix):
    """An edit for :func:`test_checkpoint.rewrite` setting every attribute whose dotted path ends with
    ``suffix`` (``integrator.dt``) to a value, its digest recomputed (a forgery anyone can make)."""
    def walk(node, path, value, hits):
        if isinstance(node, dict):
            if "object" in node:
                for kv in node["state"]:
                    p = f"{path}.{kv[0]}"
                    if p.endswith("." + suffix):
                        kv[1] = value
                        hits.append(p)
                    else:
                        walk(kv[1], p, value, hits)
            for key in ("list", "tuple"):
                for v in node.get(key, []):
                    walk(v, path, value, hits)

    def make(value):
        def edit(meta, arrays):
            hits = []
            walk(meta["tree"], "run", value, hits)
            assert hits, suffix
        return edit
    return make


@pytest.mark.parametrize("suffix,value,named", [
    ("integrator.dt", -0.09, "dt"), ("max_steps", 10 ** 6, "max_steps"), ("sim.body_force", 0.5, "body_force"),
    ("watch_every", 0, "watch_every"), ("thermostat.n_layers", 0, "n_layers"), ("nlist.finder", "nosuch", "finder"),
    ("speed_limit", 1e300, "speed_limit"), ("info.f_p", 123.0, "f_p"), ("sample_every", 1, "sample_every"),
    ("check_every", 0, "check_every"), ("step_count", 10 ** 6, "step count"), ("sim.time", -5.0, "clock"),
])
def test_a_resume_rederives_every_scene_value_and_refuses_an_edited_one(tmp_path, capsys, suffix, value, named):
    from test_checkpoint import rewrite
    from refsim.runner import CHECKPOINT
    out = _pd_checkpoint(tmp_path)
    good = (out / CHECKPOINT).read_bytes()
    rewrite(out / CHECKPOINT, _edit_attr(suffix)(value))
    before = _tree(out)
    capsys.readouterr()
    assert main(["run", "--resume", str(out), "--quiet", "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert _one_line(err) and named in err, err
    assert _tree(out) == before                   # nothing written: no result, the checkpoint kept
    (out / CHECKPOINT).write_bytes(good)           # the genuine one resumes
    assert main(["run", "--resume", str(out), "--quiet", "--no-plot"]) == 0
    assert json.loads((out / "result.json").read_text())["steps"] == 200


def test_an_edited_observer_interval_or_series_is_refused(tmp_path, capsys):
    from test_checkpoint import rewrite
    from refsim.runner import CHECKPOINT
    out = _pd_checkpoint(tmp_path)
    good = (out / CHECKPOINT).read_bytes()

    def interval(meta, arrays):
        obs = [kv for kv in meta["tree"]["state"] if kv[0] == "sim"][0][1]
        obs = [kv for kv in obs["state"] if kv[0] == "observers"][0][1]
        obs["list"][0]["tuple"][1] = 0              # COM velocity every 0 steps
    rewrite(out / CHECKPOINT, interval)
    assert main(["run", "--resume", str(out), "--quiet", "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert _one_line(err) and "observer intervals" in err

    def short_series(meta, arrays):              # the first series saved: the COM velocity's times
        name = re.search(r'"floats": "(a[0-9]+)"', json.dumps(meta["tree"])).group(1)
        arrays[name] = arrays[name][:3].copy()
    (out / CHECKPOINT).write_bytes(good)
    rewrite(out / CHECKPOINT, short_series)
    assert main(["run", "--resume", str(out), "--quiet", "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert _one_line(err) and "com.t" in err


def _float_lists(node, found):
    if isinstance(node, dict):
        if "list" in node and len(node["list"]) >= 8 and all(type(v) is float for v in node["list"]):
            found.append(node)
        for v in node.values():
            _float_lists(v, found)
    elif isinstance(node, list):
        for v in node:
            _float_lists(v, found)
    return found


def _manifest(path):
    import zipfile
    with zipfile.ZipFile(path) as zf, zf.open("meta.npy") as fp:
        return json.loads(np.lib.format.read_array(fp).tobytes())


def test_series_are_arrays_in_the_npz_not_json_and_old_checkpoints_still_resume(tmp_path, capsys):
    """Format 3 keeps the observer series as float64 members (the manifest's size does not grow with
    the steps); a format 2 checkpoint (series as JSON) still resumes, to the same result."""
    from test_checkpoint import rewrite
    from refsim import checkpoint as C
    from refsim.runner import CHECKPOINT
    out = _pd_checkpoint(tmp_path, steps=40)
    small = (out / CHECKPOINT)
    meta = _manifest(small)
    assert meta["version"] == 3 and not _float_lists(meta["tree"], [])
    size40 = len(json.dumps(meta))
    out2 = _pd_checkpoint(tmp_path / "b", steps=160)
    assert len(json.dumps(_manifest(out2 / CHECKPOINT))) - size40 < 200      # 30 more samples of 2 series

    def as_version_2(meta, arrays):                # what refsim wrote before issue 31
        def back(node):
            if isinstance(node, dict):
                if "floats" in node:
                    vals = arrays.pop(node.pop("floats")).tolist()
                    node["list"] = vals
                for v in list(node.values()):
                    back(v)
            elif isinstance(node, list):
                for v in node:
                    back(v)
        back(meta["tree"])
        meta["version"] = 2
    shutil_copy = __import__("shutil").copytree
    shutil_copy(out2, tmp_path / "v2")
    rewrite(tmp_path / "v2" / CHECKPOINT, as_version_2)
    assert _manifest(tmp_path / "v2" / CHECKPOINT)["version"] == 2
    assert _float_lists(_manifest(tmp_path / "v2" / CHECKPOINT)["tree"], [])
    assert main(["run", "--resume", str(out2), "--quiet", "--no-plot"]) == 0
    assert main(["run", "--resume", str(tmp_path / "v2"), "--quiet", "--no-plot"]) == 0
    a, b = refsim.Result.load(out2), refsim.Result.load(tmp_path / "v2")
    assert a.mu_eff == b.mu_eff and np.array_equal(a.series["com_velocity"], b.series["com_velocity"])
    assert C.FORMAT_VERSION == 3


def test_a_manifest_over_its_cap_is_refused_before_it_is_parsed(tmp_path, capsys, monkeypatch):
    from refsim import checkpoint as C
    out = _pd_checkpoint(tmp_path)
    monkeypatch.setattr(C, "MAX_MANIFEST_BYTES", 1000)
    assert main(["run", "--resume", str(out), "--quiet", "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert _one_line(err) and "manifest" in err and "1000" in err


# ------------------------------------------------------------------ more silently wrong answers
@pytest.mark.parametrize("g", ["0", "1e-300", "1e-9"])
def test_a_body_force_lost_in_rounding_noise_is_refused(tmp_path, capsys, g):
    assert main(["run", "--method", "sph", "--body-force", g, "--steps", "5", "--quiet", "--no-plot",
                 "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert _one_line(err) and "body_force" in err and not (tmp_path / "r" / "result.json").exists()
    with pytest.raises(refsim.SceneError, match="body_force"):
        sw.define_sweep(["analytic"], [0.0], 1, body_forces=[float(g)])
    refsim.make_scene(method="pd", body_force=1e-8)          # the floor itself is allowed


def test_a_measured_transient_with_fixed_steps_is_refused_not_ignored(tmp_path, capsys):
    for extra in (["--steps", "10"], ["--time", "1"]):
        assert main(["run", "--method", "analytic", "--transient", "measured", *extra, "--quiet", "--no-plot",
                     "--out", str(tmp_path / "r")]) == 2
        err = capsys.readouterr().err
        assert _one_line(err) and "transient" in err
    refsim.make_scene(method="pd", transient="measured")     # until steady: fine


def test_fig7_existing_pools_folders_by_their_sweep_json_not_their_name(tmp_path, monkeypatch, capsys):
    import csv
    import shutil
    from refsim import registry, reproduce
    from test_resolution import _Coarse
    monkeypatch.setitem(reproduce.PRESETS, "resolution",
                        {**reproduce.PRESETS["resolution"], "methods": ["coarse"],
                         "resolution_particles": {"coarse": [1600, 3600]}})
    plugin = _Coarse()
    registry.register(plugin, name="test-coarse-hostile")
    try:
        assert main(["reproduce", "fig7", "--resolution", "--workers", "1", "--out", str(tmp_path)]) == 0
        rows = list(csv.DictReader(open(tmp_path / "fig7_resolution.csv")))
        shutil.copytree(tmp_path / "coarse_N3600", tmp_path / "coarse_N1600_x")      # N = 3600 runs, named 1600
        assert _sweep(tmp_path / "coarse_N1600_y", "--particles", "1600") == 0        # another method's sweep
        capsys.readouterr()
        assert main(["reproduce", "fig7", "--resolution", "--existing", "--out", str(tmp_path)]) == 0
        cap = capsys.readouterr()
        assert "coarse_N1600_x left out" in cap.out and "coarse_N1600_y left out" in cap.out
        assert list(csv.DictReader(open(tmp_path / "fig7_resolution.csv"))) == rows
    finally:
        registry.unregister(plugin)


def test_a_stopped_runs_advice_is_shell_quoted():
    import shlex
    import signal
    from refsim.runner import RunInterrupted
    folder = Path("sw q ~") / "run"
    assert f"refsim run --resume {shlex.quote(str(folder))}" in str(RunInterrupted(signal.SIGTERM, 5, folder))


# ------------------------------------------------------------------ the hostile folder (Hypothesis)
from hypothesis import HealthCheck, given, settings, strategies as st   # noqa: E402


@pytest.fixture(scope="module")
def templates(tmp_path_factory):
    """A finished analytic sweep, a finished analytic run and a stopped PD run (its checkpoint), made
    once; each example damages a fresh copy."""
    root = tmp_path_factory.mktemp("templates")
    assert _sweep(root / "sweep") == 0
    assert main(["run", "--method", "analytic", "--quiet", "--no-plot", "--out", str(root / "run")]) == 0
    _pd_checkpoint(root / "pd")
    return root


#: the files of a folder an example may damage, relative to the folder copy's root
TARGETS = ["sweep/sweep.json", "sweep/runs", "sweep/runs/analytic_c0.1_N2500_gdef_s1",
           "sweep/runs/analytic_c0.1_N2500_gdef_s1/result.json", "sweep/runs/analytic_c0_N2500_gdef_s0/arrays.npz",
           "sweep/summary.csv", "run/result.json", "run/arrays.npz", "pd/run/checkpoint.npz", "pd/run"]
JUNK = st.one_of(st.none(), st.booleans(), st.integers(-2 ** 70, 2 ** 70), st.floats(allow_nan=False),
                 st.text(max_size=20), st.just(1e308), st.just(-1e308),
                 st.lists(st.integers(0, 3), max_size=4), st.builds(lambda: {"nested": [[[[[]]]]]}))
DAMAGE = st.one_of(
    st.tuples(st.just("delete")), st.tuples(st.just("fifo")), st.tuples(st.just("dev-zero")),
    st.tuples(st.just("link-out-file")), st.tuples(st.just("link-out-dir")), st.tuples(st.just("dir")),
    st.tuples(st.just("truncate"), st.integers(0, 400)), st.tuples(st.just("bytes"), st.binary(max_size=200)),
    st.tuples(st.just("nest"), st.integers(50, 200_000)),
    st.tuples(st.just("json"), st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12), JUNK),
    st.tuples(st.just("json-known"), st.sampled_from(["mu_eff", "v_av", "f_p", "channel_width", "scene", "seed",
                                                      "plan", "runs", "concentration", "series"]), JUNK),
)


def _damage(root: Path, target: str, how: tuple, precious: Path) -> None:
    import shutil
    p = root / target
    kind = how[0]
    if not (p.parent.is_dir() and not p.parent.is_symlink()):   # an earlier damage took its folder
        return
    regular = p.is_file() and not p.is_symlink()            # never open an earlier example's FIFO here
    if kind in ("json", "json-known"):
        if not regular:
            return
        try:
            d = json.loads(p.read_text())
        except (OSError, ValueError, RecursionError):
            return
        if isinstance(d, dict):
            import copy
            if how[1] == "runs" and isinstance(d.get("plan"), dict):      # sweep.json: a list of its plan
                d["plan"]["seeds"] = copy.deepcopy(how[2])
            d[how[1]] = copy.deepcopy(how[2])
            p.write_text(json.dumps(d))
        return
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    elif p.exists() or p.is_symlink():
        if kind == "truncate":
            if regular:
                p.write_bytes(p.read_bytes()[: how[1]])
            return
        p.unlink()
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "dev-zero":
        p.symlink_to("/dev/zero")
    elif kind == "link-out-file":
        p.symlink_to(precious / "notes.txt")
    elif kind == "link-out-dir":
        p.symlink_to(precious / "analytic_c0_N2500_gdef_s0")
    elif kind == "dir":
        p.mkdir()
    elif kind == "bytes":
        p.write_bytes(how[1])
    elif kind == "nest":
        p.write_text('{"plan": ' + _nest(how[1]) + "}")


VERBS = [["fit", "{sweep}"], ["fit", "{sweep}", "--export", "{exports}/c.json"], ["plot", "{sweep}", "--summary-only"],
         ["plot", "{run}"], [*SWEEP, "--out", "{sweep}"], ["run", "--resume", "{pd}", "--quiet", "--no-plot"],
         ["run", "--method", "analytic", "--quiet", "--no-plot", "--out", "{run}"]]


def _api_sweep(root):
    from refsim.sweep import sweep
    return sweep(["analytic"], [0.0, 0.1], 2, out=root / "sweep", progress=None)


def _api_summary(root):
    from refsim.sweep import load_done
    for d in sorted((root / "sweep" / "runs").iterdir()) if (root / "sweep" / "runs").is_dir() else []:
        load_done(d, {})


#: the Python API's entry points that read (or write into) a folder, each with the folder it gets
API = [("Result.load", lambda root: refsim.Result.load(root / "run")),
       ("refsim.resume", lambda root: refsim.resume(root / "pd" / "run")),
       ("refsim.run(out=)", lambda root: refsim.run(method="analytic", out=root / "run")),
       ("refsim.sweep.sweep", _api_sweep),
       ("refsim.sweep.load_done", _api_summary),
       ("refsim.animate.load_frames", lambda root: __import__("refsim.animate").animate.load_frames(root / "run"))]


#: the most a verb may add to the process's peak resident memory on a hostile folder (the caps on what
#: is read are 64 MiB of JSON and 4 GiB of arrays; the templates' arrays are kilobytes)
MAX_RSS_GROWTH_KB = 512 * 1024


def _peak_rss_kb() -> int:
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss      # kilobytes on Linux


def _hostile_api(tmp_path_factory, templates, damages, entry):
    """An API entry point on a damaged folder: the answer, a :class:`refsim.SceneError` (what the CLI
    turns into exit 2) or, for a file that is not there, Python's own ``OSError`` naming it; never
    another exception, a write outside or a hang."""
    import shutil
    base = tmp_path_factory.mktemp("hostile_api")
    precious = _sentinel(base)
    root = base / "copy"
    shutil.copytree(templates, root, symlinks=True)
    for target, how in damages:
        _damage(root, target, how, precious)
    before = _tree(precious)
    name, call = API[entry]
    t0, rss0 = time.monotonic(), _peak_rss_kb()
    import faulthandler
    faulthandler.dump_traceback_later(120, exit=True, file=sys.__stderr__)
    try:
        call(root)
    except refsim.SceneError:
        pass
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError) as exc:
        assert exc.filename, (name, damages, exc)
    finally:
        faulthandler.cancel_dump_traceback_later()
    assert _tree(precious) == before, (name, damages)
    assert time.monotonic() - t0 < 60, (name, damages)
    assert _peak_rss_kb() - rss0 < MAX_RSS_GROWTH_KB, (name, damages)
    shutil.rmtree(base, ignore_errors=True)


def _hostile_folder(tmp_path_factory, templates, capsys, damages, verb):
    import shutil
    base = tmp_path_factory.mktemp("hostile")
    precious = _sentinel(base)
    root = base / "copy"
    shutil.copytree(templates, root, symlinks=True)
    (base / "exports").mkdir()
    for target, how in damages:
        _damage(root, target, how, precious)
    before = _tree(precious)
    argv = [a.format(sweep=root / "sweep", run=root / "run", pd=root / "pd" / "run", exports=base / "exports")
            for a in VERBS[verb]]
    capsys.readouterr()
    t0, rss0 = time.monotonic(), _peak_rss_kb()
    import faulthandler
    faulthandler.dump_traceback_later(120, exit=True, file=sys.__stderr__)     # a hang fails the test run, with its stack
    try:
        rc = main(argv)
    except SystemExit as exc:               # argparse: exit 2 with its usage lines
        rc = exc.code
    finally:
        faulthandler.cancel_dump_traceback_later()
    cap = capsys.readouterr()
    assert rc in (0, 1, 2), (argv, damages, rc)
    assert "Traceback" not in cap.err, (argv, damages, cap.err)
    if rc == 2:          # one error line (after any notes of runs left out on the way)
        lines = [ln for ln in cap.err.splitlines() if not ln.startswith("note: ")]
        assert len(lines) == 1 and lines[0].startswith("refsim: error:"), (argv, damages, cap.err)
    assert _tree(precious) == before, (argv, damages)
    assert time.monotonic() - t0 < 60, (argv, damages)
    assert _peak_rss_kb() - rss0 < MAX_RSS_GROWTH_KB, (argv, damages)          # bounded memory too
    shutil.rmtree(base, ignore_errors=True)


HOSTILE = dict(damages=st.lists(st.tuples(st.sampled_from(TARGETS), DAMAGE), min_size=1, max_size=3),
               verb=st.integers(0, len(VERBS) - 1))


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(**HOSTILE)
def test_a_hostile_folder_gets_the_answer_or_one_line_never_a_traceback_or_a_write_outside(
        tmp_path_factory, templates, capsys, damages, verb):
    _hostile_folder(tmp_path_factory, templates, capsys, damages, verb)


@settings(max_examples=int(os.environ.get("REFSIM_HOSTILE_API_EXAMPLES", "30")), deadline=None,
          suppress_health_check=list(HealthCheck))
@given(damages=HOSTILE["damages"], entry=st.integers(0, len(API) - 1))
def test_the_python_api_on_a_hostile_folder_answers_or_raises_scene_error(tmp_path_factory, templates, damages,
                                                                          entry):
    _hostile_api(tmp_path_factory, templates, damages, entry)


@pytest.mark.slow
@settings(max_examples=int(os.environ.get("REFSIM_HOSTILE_EXAMPLES", "10000")), deadline=None,
          suppress_health_check=list(HealthCheck), derandomize=True, database=None)
@given(**HOSTILE)
def test_a_hostile_folder_many_examples(tmp_path_factory, templates, capsys, damages, verb):
    """The suite above over 10 000 examples (CI's slow part; REFSIM_HOSTILE_EXAMPLES sets another
    count).  Derandomised: every machine runs the same examples, so a clean run here is a clean run
    in CI, and a failure found once is found again."""
    _hostile_folder(tmp_path_factory, templates, capsys, damages, verb)


def test_fit_tells_of_unreadable_or_linked_runs_and_reads_no_runs_folder_elsewhere(tmp_path, capsys):
    import shutil
    out = tmp_path / "s"
    assert _sweep(out) == 0
    bad = _result_file(out, 0.1, 1)
    bad.write_text("{not json")
    linked = _result_file(out, 0.1, 0).parent
    shutil.copytree(linked, tmp_path / "elsewhere")
    shutil.rmtree(linked)
    linked.symlink_to(tmp_path / "elsewhere")
    capsys.readouterr()
    assert main(["fit", str(out)]) == 0
    err = capsys.readouterr().err
    assert "left out runs/analytic_c0.1_N2500_gdef_s1: unreadable" in err
    assert "left out runs/analytic_c0.1_N2500_gdef_s0: a symbolic link" in err
    shutil.move(str(out / "runs"), str(tmp_path / "runs2"))
    (out / "runs").symlink_to(tmp_path / "runs2")
    assert main(["fit", str(out)]) == 2
    assert _one_line(capsys.readouterr().err)


@pytest.mark.parametrize("kind", ["fifo", "dev-zero"])
def test_a_checkpoint_that_is_a_fifo_or_a_device_is_named_as_such(tmp_path, capsys, kind):
    from refsim.runner import CHECKPOINT
    out = _pd_checkpoint(tmp_path)
    (out / CHECKPOINT).unlink()
    if kind == "fifo":
        os.mkfifo(out / CHECKPOINT)
    else:
        (out / CHECKPOINT).symlink_to("/dev/zero")
    capsys.readouterr()
    assert main(["run", "--resume", str(out), "--quiet", "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert _one_line(err) and ("a FIFO" if kind == "fifo" else "a device") in err


@pytest.mark.parametrize("name", ["summary.csv", "sweep.json"])
def test_a_sweep_whose_summary_or_spec_is_a_folder_is_refused_before_any_work(tmp_path, capsys, name):
    """Found by the hostile-folder suite: a folder named summary.csv gave a traceback after every run."""
    import shutil
    out = tmp_path / "s"
    assert _sweep(out) == 0
    shutil.rmtree(out / "runs")
    (out / name).unlink()
    (out / name).mkdir()
    capsys.readouterr()
    assert _sweep(out, "--overwrite") == 2
    err = capsys.readouterr().err
    assert _one_line(err) and name in err and not (out / "runs").exists()


@pytest.mark.parametrize("scene", [None, [1, 2], "pd", {"method": {"x": 1}}])
def test_a_result_whose_scene_is_not_a_scene_is_left_out_not_a_traceback(tmp_path, capsys, scene):
    """Found by the hostile-folder suite: ``"scene": null`` in one result.json was a TypeError in fit."""
    out = tmp_path / "s"
    assert _sweep(out) == 0
    path = _result_file(out, 0.1, 1)
    d = json.loads(path.read_text())
    d["scene"] = scene
    path.write_text(json.dumps(d))
    capsys.readouterr()
    assert main(["fit", str(out)]) == 0
    assert "left out runs/analytic_c0.1_N2500_gdef_s1: a result of another scene" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["arrays.npz", "result.json", "run.png", "checkpoint.npz"])
def test_run_out_with_a_folder_where_a_file_goes_is_refused_before_the_run(tmp_path, capsys, name):
    """Found by the hostile-folder suite: a folder named arrays.npz failed the run at its end."""
    out = tmp_path / "run"
    assert main(["run", "--method", "analytic", "--quiet", "--no-plot", "--out", str(out)]) == 0
    p = out / name
    if p.exists():
        p.unlink()
    p.mkdir()
    for extra in ([], ["--overwrite"]):
        capsys.readouterr()
        assert main(["run", "--method", "analytic", "--quiet", "--out", str(out), *extra]) == 2
        err = capsys.readouterr().err
        assert _one_line(err) and name in err


@pytest.mark.parametrize("key,value", [("concentration", ""), ("concentration", {"nested": [[]]}),
                                       ("density", [1]), ("parabola_deviation", True), ("parameters", None)])
def test_a_result_with_a_number_of_the_wrong_type_is_left_out_not_a_traceback(tmp_path, capsys, key, value):
    """Found by the hostile-folder suite (1500 examples): ``"concentration": ""`` was a ValueError in fit."""
    out = tmp_path / "s"
    assert _sweep(out) == 0
    path = _result_file(out, 0.1, 1)
    d = json.loads(path.read_text())
    d[key] = value
    path.write_text(json.dumps(d))
    capsys.readouterr()
    assert main(["fit", str(out)]) == 0
    assert f"left out runs/analytic_c0.1_N2500_gdef_s1: {key} = " in capsys.readouterr().err


def test_plot_of_one_run_says_when_its_numbers_are_not_physical(tmp_path, capsys):
    """`refsim plot RUN` draws a run whose mu_eff contradicts (12) of its own numbers, but says so (a
    sweep's fit leaves it out); a field of the wrong kind is one line and exit 2, never a traceback."""
    run = tmp_path / "run"
    assert main(["run", "--method", "analytic", "--quiet", "--no-plot", "--out", str(run)]) == 0
    d = json.loads((run / "result.json").read_text())
    (run / "result.json").write_text(json.dumps({**d, "mu_eff": 2 * d["mu_eff"]}))
    capsys.readouterr()
    assert main(["plot", str(run)]) == 0
    err = capsys.readouterr().err
    assert "not a physical run" in err and "f_p w^2 / (12 v_av)" in err and (run / "run.png").exists()
    (run / "result.json").write_text(json.dumps({**d, "v_av": "fast"}))
    assert main(["plot", str(run)]) == 2
    assert _one_line(capsys.readouterr().err)


@pytest.mark.parametrize("key, value", [("channel_width", 1e308), ("f_p", 1e308), ("v_av", 1e-308)])
def test_plot_of_a_run_with_a_huge_value_is_not_a_traceback(tmp_path, capsys, key, value):
    """Found by the 10 000-example run in CI: channel_width = 1e308 overflowed ``w ** 2`` in the
    physical check of `refsim plot RUN` (OverflowError); products overflow to inf, which the check
    names."""
    run = tmp_path / "run"
    assert main(["run", "--method", "analytic", "--quiet", "--no-plot", "--out", str(run)]) == 0
    d = json.loads((run / "result.json").read_text())
    (run / "result.json").write_text(json.dumps({**d, key: value}))
    capsys.readouterr()
    assert main(["plot", str(run)]) in (0, 1)
    err = capsys.readouterr().err
    assert "not a physical run" in err and "Traceback" not in err
