"""The run planner (refsim.plan): the variance law, monotone cost, refusal before work, and a
planned run that reaches the asked standard error."""
from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

import refsim
from refsim import plan as P
from refsim.scene import SceneError

CASES = [("pd", 0.0), ("pd", 0.15), ("sph", 0.15)]
CSV = Path(__file__).resolve().parents[1] / "docs" / "images" / "work_precision.csv"


def test_table_is_the_measured_csv():
    """The built-ins' cost models hold exactly what the committed work-precision data give."""
    table = P.table_from_csv(CSV)
    assert table
    for (method, c), rows in table.items():
        assert P.model_of(method).measured[c] == rows, (method, c)
    assert {(m, c) for m in ("pd", "sph") for c in P.model_of(m).measured} == set(table)


@settings(max_examples=40)
@given(case=st.sampled_from(CASES), r=st.floats(0.005, 0.2), k=st.floats(1.1, 4.0),
       n=st.sampled_from([1600, 2500, 10000]))
def test_window_follows_variance_law(case, r, k, n):
    """At fixed N the averaging window scales as 1/rtol^2 (SE ~ A / sqrt(T)) once rtol is below the
    relative noise s (window > 2 tau); above it the floor is already met and only the blocking
    term asks for a window, so a tighter rtol buys at least k^2 more window."""
    m, c = case
    a = P.plan_run(m, c, r, n_particles=n, max_cpu_seconds=1e12)
    b = P.plan_run(m, c, r / k, n_particles=n, max_cpu_seconds=1e12)
    ratio = b.window / a.window
    assert ratio >= k ** 2 * (1 - 1e-9)
    if r < P.predict(m, c, r, n)["s"]:
        assert ratio == pytest.approx(k ** 2, rel=1e-9)
    assert b.stderr_coefficient == pytest.approx(a.stderr_coefficient, rel=1e-12)
    assert a.n_particles == b.n_particles == n
    assert a.dt == b.dt


@settings(max_examples=40)
@given(case=st.sampled_from(CASES), r=st.floats(0.003, 0.3), k=st.floats(1.0, 5.0),
       fixed=st.sampled_from([None, 2500]))
def test_tighter_rtol_never_cheaper(case, r, k, fixed):
    m, c = case
    loose = P.plan_run(m, c, r, n_particles=fixed, max_cpu_seconds=1e12)
    tight = P.plan_run(m, c, r / k, n_particles=fixed, max_cpu_seconds=1e12)
    assert tight.cpu_seconds >= loose.cpu_seconds * (1 - 1e-12)
    assert tight.total_time >= loose.total_time * (1 - 1e-12) or tight.n_particles != loose.n_particles


def test_run_is_longer_than_start_and_window():
    """The planned length holds the start-up (at least min_time: the runner averages only after
    it) plus a window of at least one relaxation time, as the runner requires."""
    for m, c in CASES:
        p = P.plan_run(m, c, 0.02)
        pred = P.predict(m, c, 0.02, p.n_particles)
        assert p.total_time >= max(p.start_time, pred["min_time"]) + max(p.window, pred["tau"]) * (1 - 1e-12)
        assert p.max_time == pytest.approx(P.MAX_TIME_FACTOR * p.total_time)
        assert p.steps == math.ceil(p.total_time / p.dt)


@pytest.mark.parametrize("method,n", [("pd", 1600), ("pd", 10000), ("sph", 900), ("sph", 2500)])
def test_planned_dt_is_the_dt_the_method_builds(method, n):
    """dt scaled by (26) from the measured N equals the step the method picks at this N."""
    from refsim.registry import get_method
    p = P.plan_run(method, 0.0 if method == "pd" else 0.15, 0.05, n_particles=n, max_cpu_seconds=1e12)
    sc = refsim.make_scene(method=method, concentration=0.0, n_particles=n, until_steady=True)
    if method == "pd":
        from refsim_pd.params import pd_parameters
        dt = pd_parameters(n).dt
    else:
        dt = get_method("sph").time_step(sc.replace(concentration=0.15))[0]
    assert p.dt == pytest.approx(dt, rel=1e-5)   # the CSV keeps 6 digits


def test_planned_sph_step_follows_the_viscous_limit_beyond_the_measured_n():
    """Beyond N ~ 1.4e4 SPH's viscous limit (~ 1/N) binds, not the sound limit (26) that the table's
    N^-1/2 carries, and with disks the start's local limit is below it: at N = 4e4, c = 0.3 the
    method builds dt = 0.0307 (measured), the table scaled would say 0.0563."""
    from refsim.registry import get_method
    p = P.plan_run("sph", 0.3, 0.03, n_particles=40000, max_cpu_seconds=1e12)
    dt, lim = get_method("sph").time_step(refsim.make_scene(method="sph", concentration=0.3, n_particles=40000,
                                                           until_steady=True))
    assert dt == lim["viscous"] < lim["sound"]
    assert p.dt == pytest.approx(0.0307, rel=0.01)
    assert P.plan_run("sph", 0.0, 0.03, n_particles=40000, max_cpu_seconds=1e12).dt == pytest.approx(dt)


def test_pd_tau_follows_25():
    """PD's relaxation time grows as sqrt(N) (viscosity (25)), SPH's is fixed."""
    a = P.predict("pd", 0.0, 0.05, 2500)
    b = P.predict("pd", 0.0, 0.05, 10000)
    assert b["tau"] / a["tau"] == pytest.approx(2.0, rel=1e-9)
    a = P.predict("sph", 0.15, 0.05, 900)
    b = P.predict("sph", 0.15, 0.05, 3600)
    assert b["tau"] == pytest.approx(a["tau"], rel=1e-9)


def test_unreachable_rtol_raises_before_any_work(monkeypatch, tmp_path):
    from refsim import runner

    def boom(*a, **k):  # pragma: no cover - must not be reached
        raise AssertionError("a run was started")
    monkeypatch.setattr(runner, "start_run", boom)
    monkeypatch.setattr(runner, "run_simulation", boom)
    with pytest.raises(SceneError) as e:
        P.plan_run("pd", 0.15, 1e-4)
    assert e.value.field == "rtol" and "rtol >=" in str(e.value)
    with pytest.raises(SceneError):
        refsim.run(method="pd", concentration=0.15, rtol=1e-4, plan=True, out=tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_cli_refuses_unreachable_rtol_in_one_line(tmp_path, capsys):
    from refsim.cli import main
    rc = main(["run", "--method", "sph", "--concentration", "0.15", "--rtol", "0.0001", "--out",
               str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "rtol" in err
    assert not (tmp_path / "o").exists()


def test_given_particles_are_kept_and_n_is_chosen_otherwise():
    p = P.plan_run("pd", 0.15, 0.05, n_particles=2500)
    assert p.n_particles == 2500 and p.n_given and "as given" in p.reason
    q = P.plan_run("pd", 0.15, 0.05)
    assert not q.n_given and q.cpu_seconds <= p.cpu_seconds * (1 + 1e-12)
    assert "cheapest" in q.reason


def test_fixed_length_runs_are_not_planned():
    plan, fields = P.plan_fields(method="pd", particles=900, steps=10, rtol=0.01)
    assert plan is None and fields == {"method": "pd", "particles": 900, "steps": 10, "rtol": 0.01}


def test_cli_prints_the_plan_and_keeps_user_fields(tmp_path, capsys):
    """SPH at c = 0 (no noise: the run stops as soon as the start-up is over) is the cheap case."""
    from refsim.cli import main
    rc = main(["run", "--method", "sph", "--particles", "900", "--rtol", "0.01", "--max-time", "400",
               "--out", str(tmp_path / "o"), "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0
    assert out.startswith("plan: chose N = 900, dt = ") and "because" in out
    res = refsim.Result.load(tmp_path / "o") if hasattr(refsim.Result, "load") else None
    if res is not None:
        assert res.scene["max_time"] == 400 and res.n_particles == 900


@pytest.mark.slow
def test_planned_run_reaches_asked_stderr():
    """SPH at c = 0.15 (disk noise, about 20 CPU s): the run made with the plan stops by the
    steady-state rule with the asked relative standard error of mu_eff, in about the planned
    simulated time."""
    rtol = 0.03
    plan, fields = P.plan_fields(method="sph", concentration=0.15, rtol=rtol, seed=2, particles=900)
    res = refsim.run(**fields)
    assert res.stopped_because.startswith("steady state")
    assert res.mu_eff_stderr / res.mu_eff <= rtol
    assert res.time <= plan.max_time
    assert 0.3 * plan.total_time <= res.time <= plan.max_time


def test_a_start_from_a_measured_mu_rel_is_planned_with_its_shorter_wait():
    """SPH waits tau_s ln(A0 / (rtol / 4)) before averaging: from a measured start_mu_rel A0 = 0.15
    instead of (34) - 1, so the planned steady start and min_time shrink by that ratio (0.58 at
    c = 0.3); PD waits 3 tau from every start, and its plan does not change."""
    import refsim_sph.method as M
    from refsim import api
    base = dict(method="sph", concentration=0.3, n_particles=40000, rtol=0.03)
    paper, _ = api.plan(**base)
    warm, _ = api.plan(**base, init="suspension", start_mu_rel=2.43)
    sc = refsim.make_scene(**base, until_steady=True)
    ratio = M.SPHMethod.run_times(sc.replace(init="suspension", start_mu_rel=2.43), 1.0, True)[0] / \
        M.SPHMethod.run_times(sc, 1.0, True)[0]
    assert ratio == pytest.approx(math.log(0.15 / 0.0075) / math.log((refsim.theory.fit34(0.3) - 1) / 0.0075), rel=1e-9)
    assert warm.start_time == pytest.approx(ratio * paper.start_time, rel=1e-12)
    assert warm.total_time < paper.total_time and warm.cpu_seconds < paper.cpu_seconds
    pd = dict(method="pd", concentration=0.3, n_particles=10000, rtol=0.03)
    assert api.plan(**pd)[0].total_time == api.plan(**pd, init="suspension", start_mu_rel=2.0)[0].total_time
