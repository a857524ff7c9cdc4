"""Run and sweep folders a hostile or careless user cannot turn against refsim (issue 31): nothing
written or deleted outside the named folder, nothing silently wrong with exit 0, nothing read without
bound.  Each test fails on the refsim before issue 31."""
from __future__ import annotations

import json
import math
import os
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
    assert main(["plot", str(out)]) == 1
    assert "symbolic link" in capsys.readouterr().out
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
