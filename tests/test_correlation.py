"""The exported viscosity correlation (refsim fit SWEEP --export, refsim.load_correlation):
round trips from exact and noisy sweeps, the power-law table, refusals of bad files and bad targets."""
from __future__ import annotations

import csv
import json
import math
import os
import re
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import refsim
from refsim import registry, sweep as sw, theory
from refsim.cli import main
from refsim.correlation import CorrelationError, OutOfRangeError
from refsim_analytic.method import AnalyticMethod
from test_sweep import NOISY


def _sweep(out, methods="analytic", concentrations=(0.0, 0.1, 0.2, 0.3), seeds=1, **kw):
    with ThreadPoolExecutor(2) as ex:
        sw.sweep(methods, list(concentrations), seeds, particles=kw.pop("particles", [900]), out=out,
                 executor=ex, progress=False, **kw)
    return out


def _export(capsys, sweep_dir, target, **select):
    capsys.readouterr()
    assert main(["fit", str(sweep_dir), "--export", str(target)]) == 0
    out = capsys.readouterr().out
    assert f"wrote {target} and {target.with_suffix('.csv')}" in out
    return refsim.load_correlation(target, **select)


def _read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def analytic_sweep(tmp_path_factory):
    return _sweep(tmp_path_factory.mktemp("corr") / "s", seeds=2)


@pytest.fixture
def noisy(monkeypatch):
    monkeypatch.setenv("REFSIM_TEST_DELAY", "0")
    registry.register(NOISY, name="test-noisy")
    yield "noisy"
    registry.unregister(NOISY)


# --------------------------------------------------------------------------- round trips
def test_analytic_sweep_round_trips_the_paper_fit(tmp_path, capsys, analytic_sweep):
    """analytic's mu_rel is exactly (34): the exported and reloaded correlation gives k = 28.5 and (34)."""
    target = tmp_path / "corr.json"
    corr = _export(capsys, analytic_sweep, target)
    assert abs(corr.k - 28.5) < 1e-9 and corr.k_err < 1e-9
    c = np.linspace(0, 0.3, 31)
    assert np.allclose(corr(c), theory.fit34(c), rtol=0, atol=1e-12)
    assert abs(corr(0.15) - theory.fit34(0.15)) < 1e-12 and isinstance(corr(0.15), float)
    assert corr.stderr(0.3) == pytest.approx(0.3 ** 3 * corr.k_err, rel=1e-12, abs=0)
    assert corr.c_range == (0.0, 0.3)
    assert (corr.method, corr.n_particles, corr.body_force) == ("analytic", 900, None)
    assert corr.resolution == pytest.approx(0.05 * 30)              # R/a = radius_ratio round(sqrt(N))
    assert corr.carrier == {"type": "newtonian"} and not corr.has_power_law
    assert corr.refsim_version == refsim.__version__
    doc = json.loads(target.read_text())                              # plain JSON, data only
    assert doc["schema"] == "refsim.viscosity-correlation" and doc["schema_version"] == 1
    e = doc["relative_viscosity"][0]
    assert e["model"]["name"] == "einstein-cubic" and e["model"]["covariance"] == [[corr.k_err ** 2]]
    assert e["validity"]["f_p_min"] == e["validity"]["f_p_max"] > 0
    assert [p["c"] for p in e["data"]] == [0.0, 0.1, 0.2, 0.3] and all(p["runs"] == 2 for p in e["data"])
    assert doc["power_law"] == []
    rows = _read_csv(target.with_suffix(".csv"))
    assert [float(r["c"]) for r in rows] == [0.0, 0.1, 0.2, 0.3]
    for r in rows:
        assert r["table"] == "relative_viscosity" and r["method"] == "analytic" and r["schema_version"] == "1"
        assert abs(float(r["k"]) - 28.5) < 1e-9 and float(r["R_over_a"]) == 1.5 and r["body_force"] == "default"
        assert abs(float(r["mu_rel"]) - theory.fit34(float(r["c"]))) < 1e-12
        assert abs(float(r["mu_rel_fit"]) - theory.fit34(float(r["c"]))) < 1e-9


@pytest.mark.parametrize("c", [0.3000001, -1e-9, float("nan"), [0.1, 0.35]])
def test_out_of_range_concentrations_are_refused(tmp_path, capsys, analytic_sweep, c):
    corr = _export(capsys, analytic_sweep, tmp_path / "corr.json")
    with pytest.raises(OutOfRangeError, match=r"outside the range .* \[0, 0\.3\] .*does not extrapolate"):
        corr(c)
    with pytest.raises(OutOfRangeError):
        corr.stderr(c)
    with pytest.raises(CorrelationError, match="no power-law table"):
        corr.n(0.1)


def test_noisy_sweep_round_trips_the_weighted_fit(tmp_path, capsys, noisy):
    """Seed-dependent mu_eff (5 % scatter): the file carries the GLS fit of the sweep, k and its error,
    and the loaded correlation evaluates 1 + 2c + k c^3 with that k; k scatters about 28.5 accordingly."""
    out = _sweep(tmp_path / "s", methods=noisy, seeds=4)
    fit = sw.fit_sweep(out)["cubic"][0]
    assert fit["weighted"]
    corr = _export(capsys, out, tmp_path / "noisy.json")
    assert corr.k == fit["k"] and corr.k_err == fit["k_err"]
    assert corr.k != pytest.approx(28.5, abs=1e-6)                   # the noise shows ...
    assert abs(corr.k - 28.5) < 4 * corr.k_err                       # ... within its stated error
    for c in (0.0, 0.05, 0.2, 0.3):
        assert corr(c) == pytest.approx(1 + 2 * c + fit["k"] * c ** 3, rel=1e-14)
        assert corr.stderr(c) == pytest.approx(c ** 3 * fit["k_err"], rel=1e-14, abs=0)
    e = corr.entry
    assert e["model"]["fit"]["weighted"] and e["model"]["fit"]["chi2_dof"] == pytest.approx(fit["chi2_dof"])
    summary = {float(r["concentration"]): r for r in _read_csv(out / "summary.csv")}
    for p in e["data"]:
        assert p["mu_rel"] == pytest.approx(float(summary[p["c"]]["mu_rel"]), rel=1e-12)
        assert p["runs"] == 4
    assert e["reference"]["runs"] == 4 and e["reference"]["mu_f_std"] > 0


def test_power_law_table_over_body_forces(tmp_path, capsys):
    """Body forces swept: one k per body force (selected by body_force=), and the table of (13):
    n(c) = 1 and ln M piecewise linear between the nodes M = mu0 (1 + 2c + 28.5 c^3)."""
    out = _sweep(tmp_path / "s", concentrations=(0.0, 0.2, 0.3), body_forces=[1e-4, 2e-4, 4e-4])
    target = tmp_path / "pl.json"
    capsys.readouterr()
    assert main(["fit", str(out), "--export", str(target)]) == 0
    with pytest.raises(CorrelationError, match=r"3 relative_viscosity entries match.*g = 0\.0001; .*g = 0\.0004"):
        refsim.load_correlation(target)
    with pytest.raises(CorrelationError, match="no relative_viscosity entry matches"):
        refsim.load_correlation(target, body_force=3e-4)
    corr = refsim.load_correlation(target, method="analytic", n_particles=900, body_force=2e-4)
    assert corr.body_force == 2e-4 and abs(corr.k - 28.5) < 1e-9 and corr.has_power_law
    assert corr.power_law_range == (0.0, 0.3)
    mu0 = refsim.run(method="analytic", n_particles=900).mu_eff
    for c in (0.0, 0.2, 0.3):                                          # at the nodes: the fits themselves
        assert abs(corr.n(c) - 1) < 1e-9 and abs(corr.M(c) / (mu0 * theory.fit34(c)) - 1) < 1e-9
    c = 0.25                                                           # between: n linear, ln M linear
    lnM = 0.5 * (math.log(mu0 * theory.fit34(0.2)) + math.log(mu0 * theory.fit34(0.3)))
    assert abs(corr.n(c) - 1) < 1e-9 and corr.M(c) == pytest.approx(math.exp(lnM), rel=1e-9)
    assert corr.M(0.25) < 0.5 * (corr.M(0.2) + corr.M(0.3)) * (1 - 1e-3)  # geometric, not arithmetic, mean
    t = (0.13 - 0.0) / 0.2
    nodes = corr.table["nodes"]
    assert corr.n_stderr(0.13) == pytest.approx(math.hypot((1 - t) * nodes[0]["n_err"], t * nodes[1]["n_err"]))
    assert np.shape(corr.M(np.array([0.0, 0.1, 0.3]))) == (3,)
    with pytest.raises(OutOfRangeError, match=r"power law \(13\).*\[0, 0\.3\]"):
        corr.n(0.31)
    doc = json.loads(target.read_text())
    (table,) = doc["power_law"]
    assert table["body_forces"] == [1e-4, 2e-4, 4e-4] and table["validity"]["f_p_min"] == pytest.approx(1e-4)
    assert table["validity"]["f_p_max"] == pytest.approx(4e-4) and table["model"]["name"] == "power-law-13"
    assert "ln M" in table["model"]["interpolation"]
    pl_rows = [r for r in _read_csv(target.with_suffix(".csv")) if r["table"] == "power_law"]
    assert [float(r["c"]) for r in pl_rows] == [0.0, 0.2, 0.3] and all(r["body_forces"] == "3" for r in pl_rows)


class PowerLawSuspension(AnalyticMethod):
    """The analytic closed form with a power-law carrier allowed at c > 0 (its mu_eff ignores c)."""

    name = "plsusp"

    def validate(self, scene) -> None:
        pass


class _PLPlugin:
    @refsim.hookimpl
    def refsim_register_methods(self):
        return [PowerLawSuspension]


def test_power_law_carrier_is_recorded(tmp_path, capsys):
    plugin = _PLPlugin()
    registry.register(plugin, name="test-plsusp")
    try:
        out = _sweep(tmp_path / "s", methods="plsusp", concentrations=(0.0, 0.2), carrier="power-law",
                     behavior_index=0.7, consistency=0.5)
        corr = _export(capsys, out, tmp_path / "pl.json")
    finally:
        registry.unregister(plugin)
    assert corr.carrier["type"] == "power-law" and corr.carrier["behavior_index"] == 0.7
    assert corr.carrier["consistency"] == 0.5 and corr.carrier["consistency_used"] == [0.5]
    assert corr.k == pytest.approx(-2 / 0.2 ** 2)                      # mu_rel = 1: k c^3 cancels the 2c
    row = _read_csv(tmp_path / "pl.csv")[0]
    assert (row["carrier"], row["behavior_index"], row["consistency"]) == ("power-law", "0.7", "0.5")


# --------------------------------------------------------------------------- refusals of bad files
def _edited(tmp_path, capsys, analytic_sweep, edit, name="bad.json"):
    good = tmp_path / "good.json"
    _export(capsys, analytic_sweep, good)
    doc = json.loads(good.read_text())
    text = edit(doc)
    bad = tmp_path / name
    bad.write_text(text if isinstance(text, str) else json.dumps(doc))
    return bad


def _set(path, value):
    def edit(doc):
        d = doc
        for k in path[:-1]:
            d = d[k]
        d[path[-1]] = value
    return edit


def _drop(doc, key):
    doc.pop(key)


@pytest.mark.parametrize("edit, message", [
    (_set(["schema"], "someone.else"), r"unknown schema 'someone\.else'"),
    (_set(["schema_version"], 2), r"unknown refsim\.viscosity-correlation version 2 .*reads version 1"),
    (_set(["schema_version"], "1"), r"unknown .* version '1'"),
    (lambda d: _drop(d, "schema_version"), r"version None"),
    (_set(["relative_viscosity", 0, "model", "name"], "pade"), r"unknown model 'pade'"),
    (_set(["relative_viscosity", 0, "model", "parameters", "k"], "28.5"), r"k must be a finite number"),
    (_set(["relative_viscosity", 0, "validity", "c_max"], 1.5), r"0 <= c_min <= c_max <= 1"),
    (lambda d: re.sub(r'"k": [-+.0-9eE]+', '"k": NaN', json.dumps(d), count=1), r"non-standard JSON constant NaN"),
    (lambda d: "\x80\x04K.", r"cannot read|not a JSON"),                 # a pickle is not read
    (lambda d: "[1, 2]", r"a JSON object was expected"),
])
def test_bad_files_are_refused(tmp_path, capsys, analytic_sweep, edit, message):
    bad = _edited(tmp_path, capsys, analytic_sweep, edit)
    with pytest.raises(CorrelationError, match=message):
        refsim.load_correlation(bad)


def test_a_missing_file_is_a_correlation_error(tmp_path):
    with pytest.raises(CorrelationError, match="cannot read"):
        refsim.load_correlation(tmp_path / "none.json")


# --------------------------------------------------------------------------- the export target
def _tree(root):
    return {str(p.relative_to(root)): (p.is_dir(), p.stat().st_mtime_ns) for p in root.rglob("*")}


@pytest.mark.parametrize("case", ["missing folder", "parent is a file", "target is a folder", "not json",
                                  "csv is a folder", "not writable"])
def test_a_bad_target_exits_2_before_any_fit(tmp_path, capsys, monkeypatch, analytic_sweep, case):
    work = tmp_path / "work"
    work.mkdir()
    (work / "afile").write_text("x")
    (work / "adir.json").mkdir()
    (work / "c.csv").mkdir()
    target = {"missing folder": work / "nope" / "c.json", "parent is a file": work / "afile" / "c.json",
              "target is a folder": work / "adir.json", "not json": work / "c.txt",
              "csv is a folder": work / "c.json", "not writable": work / "ro" / "c.json"}[case]
    if case == "not writable":
        (work / "ro").mkdir()
        (work / "ro").chmod(0o555)
        if os.geteuid() == 0:   # root may write anyway: let the permission check see what a user would
            real = os.access
            monkeypatch.setattr(os, "access", lambda p, mode: False if str(p) == str(work / "ro") else real(p, mode))
    before = _tree(work)
    monkeypatch.setattr(sw, "fit_sweep", lambda *a, **k: pytest.fail("fitted before the target was checked"))
    capsys.readouterr()
    try:
        assert main(["fit", str(analytic_sweep), "--export", str(target)]) == 2
    finally:
        if case == "not writable":
            (work / "ro").chmod(0o755)
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and cap.err.startswith("refsim: error: --export = ")
    assert _tree(work) == before                                       # nothing written


def test_export_is_atomic(tmp_path, capsys, monkeypatch, analytic_sweep):
    """A write that fails half-way leaves the previous export whole and no temporary file."""
    target = tmp_path / "corr.json"
    _export(capsys, analytic_sweep, target)
    old = target.read_bytes(), target.with_suffix(".csv").read_bytes()

    def fail(src, dst):
        raise OSError("disk full")
    import refsim.storage as storage
    monkeypatch.setattr(storage.os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        main(["fit", str(analytic_sweep), "--export", str(target)])
    monkeypatch.undo()
    assert (target.read_bytes(), target.with_suffix(".csv").read_bytes()) == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["corr.csv", "corr.json"]
    refsim.load_correlation(target)


def test_nothing_to_export_is_refused(tmp_path, capsys):
    """A sweep whose runs at c > 0 are all missing has no fit: exit 2, no file."""
    out = _sweep(tmp_path / "s", concentrations=(0.0, 0.1))
    for p in (out / "runs").glob("analytic_c0.1_*"):
        (p / "result.json").unlink()
    capsys.readouterr()
    assert main(["fit", str(out), "--export", str(tmp_path / "c.json")]) == 2
    assert "nothing to export" in capsys.readouterr().err
    assert not (tmp_path / "c.json").exists() and not (tmp_path / "c.csv").exists()
