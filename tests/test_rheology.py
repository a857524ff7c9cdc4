"""The rheology of a suspension above c = 0.3 (issue 14, part 2): n and M of (13) fitted seed by seed
over the swept body forces, their intervals over seeds, the Peclet and Reynolds numbers of each point,
and ``refsim fit --power-law``."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import stats

from refsim import analysis, summary, theory
from refsim.cli import main


def test_peclet_and_wall_shear_rate_are_the_closed_forms():
    """Pe = 4 pi mu R^2 gamma_dot / kT (rotational friction of a disk in a 2D fluid), inf when athermal;
    the wall shear rate f_p w / (2 mu) is the wall stress (6) over the viscosity."""
    assert theory.wall_shear_rate(2e-4, 60.0, 0.4) == pytest.approx(2e-4 * 60.0 / 0.8, rel=1e-15)
    assert theory.peclet(0.015, 3.0, 0.4, 0.0125) == pytest.approx(4 * math.pi * 0.4 * 9.0 * 0.015 / 0.0125, rel=1e-15)
    assert theory.peclet(0.015, 3.0, 0.4, 0.0) == math.inf
    with pytest.raises(ValueError):
        theory.peclet(0.015, 3.0, 0.4, -1.0)


@settings(max_examples=60, deadline=None)
@given(values=st.lists(st.floats(0.2, 5.0), min_size=2, max_size=8), scale=st.floats(0.1, 10.0),
       conf=st.sampled_from([0.68, 0.9, 0.95]))
def test_interval_over_seeds_is_the_student_t_interval(values, scale, conf):
    """mean +- t_{(1+conf)/2, k-1} s / sqrt(k); scaling the values scales the interval; the log form
    is the same interval for ln v mapped back (M positive, geometric mean)."""
    v = np.array(values)
    iv = analysis.interval_over_seeds(v, conf)
    k = len(v)
    half = stats.t.ppf(0.5 + conf / 2, k - 1) * v.std(ddof=1) / math.sqrt(k)
    assert iv.mean == pytest.approx(v.mean(), rel=1e-12) and iv.runs == k
    assert iv.hi - iv.mean == pytest.approx(half, rel=1e-9, abs=1e-12)
    assert iv.mean - iv.lo == pytest.approx(half, rel=1e-9, abs=1e-12)
    sc = analysis.interval_over_seeds(scale * v, conf)
    assert sc.hi == pytest.approx(scale * iv.hi, rel=1e-9, abs=1e-12)
    lg = analysis.interval_over_seeds(v, conf, log=True)
    ln = analysis.interval_over_seeds(np.log(v), conf)
    assert math.log(lg.mean) == pytest.approx(ln.mean, abs=1e-12)
    assert math.log(lg.lo) == pytest.approx(ln.lo, abs=1e-9) and math.log(lg.hi) == pytest.approx(ln.hi, abs=1e-9)


def test_one_seed_has_no_interval():
    iv = analysis.interval_over_seeds([0.8])
    assert iv.mean == 0.8 and iv.lo == -math.inf and iv.hi == math.inf


def _run(seed, f_p, v, w=10.0):
    return SimpleNamespace(seed=seed, f_p=f_p, v_av=v, v_av_stderr=1e-3 * v, channel_width=w)


def test_seed_by_seed_fit_removes_each_seeds_arrangement():
    """Each seed's disks slow its flow by their own factor at every body force (one arrangement per
    seed): fitting each seed on its own recovers the true n exactly, while the arrangement only moves M."""
    n_true, w = 0.8, 10.0
    f = np.array([1e-4, 3e-4, 1e-3])
    runs = [_run(s, fp, a * (fp * w / 2) ** (1 / n_true), w) for s, a in enumerate([0.9, 1.0, 1.2])
            for fp in f]
    got = summary._seed_fits(runs, 0.95)
    assert got["seeds"] == 3
    assert np.allclose(got["n_per_seed"], n_true, rtol=1e-10)
    assert got["n_lo"] <= n_true <= got["n_hi"] and got["n_hi"] - got["n_lo"] < 1e-8
    assert got["M_hi"] > got["M_lo"] * 1.05                 # the arrangements scatter M, not n


def test_fit_power_law_cli_reports_n_and_m_with_intervals(tmp_path, capsys):
    """A Newtonian closed-form suspension (analytic, fit (34)) over a decade of body forces: n = 1 in
    every seed, M = mu_s(c), and the table names the Peclet number (athermal: inf)."""
    out = tmp_path / "s"
    assert main(["sweep", "--method", "analytic", "--concentrations", "0,0.3", "--seeds", "2", "--particles",
                 "900", "--body-forces", "1e-4,3.16e-4,1e-3", "--out", str(out), "--workers", "1", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["fit", str(out), "--power-law"]) == 0
    text = capsys.readouterr().out
    assert "rheology (13)" in text and "95 % interval over seeds" in text
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("analytic") and " 0.3 " in ln)
    assert "1.0000" in line and "athermal" in line
    from refsim import sweep as sw
    mu0 = next(r.mu_eff for kw, r in sw.results(out) if kw["concentration"] == 0.0)
    for f in sw.fit_sweep(out)["power_law"]:
        assert f["seeds"] == 2 and abs(f["n_seeds"] - 1) < 1e-9
        assert f["M_seeds"] == pytest.approx(mu0 * theory.fit34(f["concentration"]), rel=1e-9)


def test_fit_power_law_needs_swept_body_forces(tmp_path, capsys):
    out = tmp_path / "one"
    assert main(["sweep", "--method", "analytic", "--concentrations", "0,0.3", "--seeds", "1", "--particles",
                 "900", "--out", str(out), "--workers", "1", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["fit", str(out), "--power-law"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--body-forces" in err


def test_reproduce_rheology_draws_n_and_m_against_c(tmp_path, monkeypatch, capsys):
    """`refsim reproduce rheology` end to end on the closed form (fast): one sweep per carrier entry
    over c x a decade of body forces x seeds, n = 1 and M / M_f = (34) at every c, PNG and CSV written."""
    from refsim import reproduce
    tiny = dict(reproduce.PRESETS["quick"], rheology_particles=900, rheology_concentrations=[0.0, 0.3, 0.5],
                rheology_seeds=2, rheology_carriers=[{"method": "analytic"}])
    monkeypatch.setitem(reproduce.PRESETS, "quick", tiny)
    assert main(["reproduce", "rheology", "--quick", "--out", str(tmp_path), "--workers", "1"]) == 0
    assert (tmp_path / "rheology.png").read_bytes()[:4] == b"\x89PNG"
    import csv
    rows = list(csv.DictReader(open(tmp_path / "rheology.csv")))
    assert [float(r["concentration"]) for r in rows] == [0.0, 0.3, 0.5]
    for r in rows:
        assert abs(float(r["n"]) - 1) < 1e-9 and int(r["seeds"]) == 2
        assert float(r["mu_rel"]) == pytest.approx(theory.fit34(float(r["concentration"])), rel=1e-9)
    assert "rheology (13)" in capsys.readouterr().out


def test_reproduce_rheology_keeps_one_power_law_carrier_over_the_body_forces(tmp_path, monkeypatch, capsys):
    """A power-law carrier's default M is matched to each body force's wall stress; swept so, every body
    force would be another fluid and (13) would return n = 1.  The rheology fixes M at the default body
    force: the closed form of a carrier with n = 0.5 comes back with n = 0.5."""
    from refsim import reproduce
    tiny = dict(reproduce.PRESETS["quick"], rheology_particles=900, rheology_concentrations=[0.0],
                rheology_seeds=1, rheology_carriers=[{"method": "analytic", "carrier": "power-law",
                                                      "behavior_index": 0.5}])
    monkeypatch.setitem(reproduce.PRESETS, "quick", tiny)
    assert main(["reproduce", "rheology", "--quick", "--out", str(tmp_path), "--workers", "1"]) == 0
    import csv
    (row,) = list(csv.DictReader(open(tmp_path / "rheology.csv")))
    assert abs(float(row["n"]) - 0.5) < 1e-9 and row["carrier"] == "power-law"
