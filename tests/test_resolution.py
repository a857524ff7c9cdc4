"""Figure 7 as a resolution study: the extrapolation fit and `refsim reproduce fig7 --resolution`."""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from refsim import registry, reproduce, theory
from refsim.analysis import fit_resolution
from refsim.cli import main
from refsim.hookspecs import hookimpl
from refsim_analytic.method import AnalyticMethod

RA = np.array([2.0, 3.0, 4.0, 5.0, 7.0, 10.0])


def test_fit_resolution_recovers_a_line_exactly():
    fit = fit_resolution(RA, 2.37 - 0.8 / RA, np.full(RA.size, 0.01))
    assert fit.mu_inf == pytest.approx(2.37, abs=1e-12) and fit.b == pytest.approx(-0.8, abs=1e-12)
    assert fit.chi2_dof == pytest.approx(0.0, abs=1e-20) and fit.points == 6


@pytest.mark.property
@settings(max_examples=25, deadline=None)
@given(mu_inf=st.floats(1.0, 3.0), b=st.floats(-2.0, 2.0), sigma=st.floats(1e-3, 0.1), seed=st.integers(0, 2**31))
def test_fit_resolution_interval_covers_the_truth_95_percent(mu_inf, b, sigma, seed):
    """Over 200 noisy studies with the stated errors the 95 % interval covers mu_inf in at least 92 %
    of them (binomial 2.7 sigma), and is at most 1.6 times the width the known errors give (the
    interval is conservative by design: Student t with 4 dof, covariance scaled up when chi2/dof > 1)."""
    rng = np.random.default_rng(seed)
    s = sigma * (1 + RA / 10)
    X = np.stack([np.ones(RA.size), 1 / RA], axis=1) / s[:, None]
    known = 1.96 * math.sqrt(np.linalg.inv(X.T @ X)[0, 0])
    hits, width = 0, []
    for _ in range(200):
        y = mu_inf + b / RA + s * rng.standard_normal(RA.size)
        f = fit_resolution(RA, y, s)
        hits += f.ci[0] <= mu_inf <= f.ci[1]
        width.append(0.5 * (f.ci[1] - f.ci[0]))
    assert hits / 200 >= 0.92
    assert np.median(width) <= 1.6 * known


def test_fit_resolution_refuses_bad_input():
    with pytest.raises(ValueError, match="2 distinct"):
        fit_resolution([5.0, 5.0], [1.0, 1.1], [0.1, 0.1])
    with pytest.raises(ValueError, match="mu_err"):
        fit_resolution([2.0, 5.0], [1.0, 1.1], [0.1, 0.0])


# --------------------------------------------------------------------------- a method with a resolution error
B_COARSE = -0.9      # mu_rel(c, R/a) = fit34(c) + B_COARSE * c / 0.3 * (a/R), plus 2 % seed noise
CALLS = {"n": 0}


class CoarseMethod(AnalyticMethod):
    """Fit (34) approached linearly in a/R (R/a = radius_ratio sqrt(N)), with seed scatter."""

    name = "coarse"

    def run(self, scene, *, progress=None, out=None, checkpoint_every=None):
        CALLS["n"] += 1
        res = super().run(scene)
        ra = scene.radius_ratio * round(math.sqrt(scene.n_particles))
        if scene.concentration > 0:
            z = np.random.default_rng([scene.seed, scene.n_particles, round(scene.concentration * 1e6)]).standard_normal()
            k = (1 + B_COARSE * scene.concentration / 0.3 / ra / theory.fit34(scene.concentration)) * (1 + 0.02 * z)
            res.mu_eff *= k
            res.v_av /= k          # mu_eff = f_p w^2 / (12 v_av) (12) still holds: refsim checks it on read
        res.wall_seconds, res.cpu_seconds = 100.0 + scene.seed + ra, 50.0 + scene.seed   # a cost to add up
        res.mu_eff_stderr = (0.004 if scene.concentration > 0 else 0.003) * res.mu_eff     # a run's own error
        if out is not None:
            res.save(out)
        return res


class _Coarse:
    @hookimpl
    def refsim_register_methods(self):
        return [CoarseMethod]


def test_reproduce_fig7_resolution_extrapolates_and_redraws_without_running(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(reproduce.PRESETS, "resolution",
                        {**reproduce.PRESETS["resolution"], "methods": ["coarse"],
                         "resolution_particles": {"coarse": [1600, 3600, 6400, 10000]}})
    plugin = _Coarse()
    registry.register(plugin, name="test-coarse")
    try:
        assert main(["reproduce", "fig7", "--resolution", "--workers", "1", "--out", str(tmp_path)]) == 0
        assert sorted(p.name for p in tmp_path.glob("coarse_N*")) == [f"coarse_N{n}" for n in (10000, 1600, 3600, 6400)]
        out = capsys.readouterr().out
        rows = list(csv.DictReader(open(tmp_path / "fig7_resolution.csv")))
        fits = {float(r["concentration"]): r for r in rows if r["kind"] == "fit"}
        for c in (0.15, 0.3):
            f = fits[c]
            assert float(f["ci_low"]) <= theory.fit34(c) <= float(f["ci_high"])
            assert float(f["slope_b"]) == pytest.approx(B_COARSE * c / 0.3, abs=4 * float(f["slope_b_err"]))
        pts = [r for r in rows if r["kind"] == "point" and float(r["concentration"]) == 0.3]
        assert sorted(float(r["r_over_a"]) for r in pts) == [2.0, 3.0, 4.0, 5.0]
        assert all(int(r["runs"]) == 3 for r in pts)
        # the cost of each point: the sum of its runs' wall and CPU seconds
        from refsim.sweep import results
        runs = [r for _, r in results(tmp_path / "coarse_N3600") if r is not None and r.concentration > 0.2]
        p3 = next(r for r in pts if float(r["r_over_a"]) == 3.0)
        assert float(p3["wall_hours"]) == pytest.approx(sum(r.wall_seconds for r in runs) / 3600, rel=1e-9)
        assert float(p3["wall_hours"]) == pytest.approx(3 * (101.0 + 3.0) / 3600, rel=1e-9)
        assert float(p3["cpu_hours"]) == pytest.approx(3 * 51.0 / 3600, rel=1e-9)
        assert "as a/R -> 0" in out
        png = (tmp_path / "fig7_resolution.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        # redraw from the finished runs: nothing runs, the same table comes out
        (tmp_path / "fig7_resolution.csv").unlink()
        n = CALLS["n"]
        assert main(["reproduce", "fig7", "--resolution", "--existing", "--out", str(tmp_path)]) == 0
        assert CALLS["n"] == n
        assert list(csv.DictReader(open(tmp_path / "fig7_resolution.csv"))) == rows
        # an extra sweep beside a point (other seeds, at c = 0.3 only: no reference of its own) is
        # pooled with it: the reference comes from the point's own folder
        assert main(["sweep", "--method", "coarse", "--concentrations", "0.3", "--seeds", "2", "--seed-start", "3",
                     "--particles", "10000", "--init", "suspension", "--start-mu-rel", "2.0", "--workers", "1",
                     "--out", str(tmp_path / "coarse_N10000_more")]) == 0
        assert main(["reproduce", "fig7", "--resolution", "--existing", "--out", str(tmp_path)]) == 0
        pooled = {(r["kind"], float(r["r_over_a"]) if r["r_over_a"] != "inf" else r["r_over_a"],
                   float(r["concentration"])): r for r in csv.DictReader(open(tmp_path / "fig7_resolution.csv"))}
        assert int(pooled[("point", 5.0, 0.3)]["runs"]) == 5
        assert int(pooled[("point", 5.0, 0.15)]["runs"]) == 3
        assert pooled[("point", 5.0, 0.3)]["start"] == "poiseuille 3, suspension mu_rel 2 2"
        assert pooled[("point", 5.0, 0.15)]["start"] == "poiseuille"
        assert pooled[("point", 4.0, 0.3)] == next(r for r in rows if r["kind"] == "point"
                                                   and float(r["r_over_a"]) == 4.0
                                                   and float(r["concentration"]) == 0.3)
        assert float(pooled[("point", 5.0, 0.3)]["mu_rel"]) != pytest.approx(
            float(next(r for r in pts if float(r["r_over_a"]) == 5.0)["mu_rel"]), rel=1e-9)
    finally:
        registry.unregister(plugin)


def test_a_one_seed_check_is_drawn_with_its_own_error_and_left_out_of_the_fit(tmp_path, monkeypatch):
    """The preset's resolution_check (the paper's R/a = 14, one seed) runs only its own concentrations
    and seeds; its point's se is the runs' own error and the fit is that of the other points alone."""
    monkeypatch.setitem(reproduce.PRESETS, "resolution",
                        {**reproduce.PRESETS["resolution"], "methods": ["coarse"],
                         "resolution_particles": {"coarse": [1600, 3600, 6400]},
                         "resolution_check": {"coarse": {"particles": [10000], "concentrations": [0.0, 0.3],
                                                         "seeds": 1}}})
    plugin = _Coarse()
    registry.register(plugin, name="test-coarse")
    try:
        assert main(["reproduce", "fig7", "--resolution", "--workers", "1", "--out", str(tmp_path)]) == 0
        from refsim.sweep import results
        check = [(kw["concentration"], kw["seed"]) for kw, r in results(tmp_path / "coarse_N10000")]
        assert sorted(check) == [(0.0, 0), (0.3, 0)]
        rows = list(csv.DictReader(open(tmp_path / "fig7_resolution.csv")))
        one = [r for r in rows if r["kind"] == "point" and r["r_over_a"] == "5.0"]
        assert [(float(r["concentration"]), int(r["runs"]), r["mu_rel_std"]) for r in one] == [(0.0, 1, ""),
                                                                                               (0.3, 1, "")]
        assert float(one[1]["mu_rel_se"]) == pytest.approx(float(one[1]["mu_rel"]) * math.hypot(0.004, 0.003),
                                                           rel=1e-9)
        pts = sorted((float(r["r_over_a"]), float(r["mu_rel"]), float(r["mu_rel_se"])) for r in rows
                     if r["kind"] == "point" and float(r["concentration"]) == 0.3 and int(r["runs"]) > 1)
        assert [q[0] for q in pts] == [2.0, 3.0, 4.0]
        want = fit_resolution(*map(np.array, zip(*pts)))
        fit = next(r for r in rows if r["kind"] == "fit" and float(r["concentration"]) == 0.3)
        assert int(fit["runs"]) == 3
        assert float(fit["mu_rel"]) == pytest.approx(want.mu_inf, rel=1e-12)
    finally:
        registry.unregister(plugin)


def test_resolution_preset_is_only_fig7_and_existing_only_with_it(tmp_path, capsys):
    assert main(["reproduce", "fig6", "--resolution", "--out", str(tmp_path)]) == 2
    assert main(["reproduce", "fig6", "--existing", "--out", str(tmp_path)]) == 2
    assert not any(tmp_path.iterdir())


def test_unfinished_runs_are_left_out_of_the_means_and_counted():
    """A run that reached its time cap (``stopped_because`` "reached max_time ...") is left out of
    the mean over seeds by default and counted in ``unfinished``; ``include_unfinished`` keeps it."""
    from types import SimpleNamespace
    from refsim.summary import summary_rows

    def res(mu, done=True):
        return SimpleNamespace(mu_eff=mu, v_av=1.0, parabola_deviation=0.0, concentration=0.3, channel_width=60.0,
                               f_p=2e-4, density=1.0, scene={"radius_ratio": 0.05}, parameters={},
                               stopped_because="steady state" if done else "reached max_time before the asked accuracy")

    def kw(c, seed):
        return {"method": "sph", "concentration": c, "n_particles": 1600, "body_force": None, "seed": seed}

    items = [(kw(0.0, s), res(1.0)) for s in range(3)] + [(kw(0.3, 0), res(2.0)), (kw(0.3, 1), res(2.2)),
                                                          (kw(0.3, 2), res(9.0, done=False))]
    row = [r for r in summary_rows(items) if r["concentration"] == 0.3][0]
    assert row["runs"] == 2 and row["unfinished"] == 1 and row["mu_rel"] == pytest.approx(2.1)
    row = [r for r in summary_rows(items, include_unfinished=True) if r["concentration"] == 0.3][0]
    assert row["runs"] == 3 and row["unfinished"] == 1 and row["mu_rel"] == pytest.approx(13.2 / 3)
