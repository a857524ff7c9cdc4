"""Starting a run from a measured relative viscosity (``start_mu_rel``), and that it does not bias mu_eff."""
import math

import pytest

import refsim
from refsim.registry import get_method
from refsim.cli import main


def test_start_mu_rel_sets_the_start_profile_and_the_transient_bound():
    m = get_method("sph")
    base = refsim.make_scene(method="sph", concentration=0.3, n_particles=1600, init="suspension")
    given = base.replace(start_mu_rel=2.5)
    par = m.parameters(base)
    w = 40 * par.a
    pure = m.v_max(base.replace(init="poiseuille"), par, w)
    assert m.v_max(given, par, w) == pytest.approx(pure / 2.5, rel=1e-14)
    assert m.v_max(base, par, w) == pytest.approx(pure / refsim.theory.fit34(0.3), rel=1e-14)
    tau = 863.0
    t_given, _ = m.run_times(given, tau, True)
    t_fit, _ = m.run_times(base, tau, True)
    tau_s = tau / (1 + 2 * 0.3)
    assert t_given == pytest.approx(tau_s * math.log(m.START_MISMATCH / (base.rtol / 4)), rel=1e-12)
    assert t_given < t_fit
    # the c = 0 reference a sweep adds to such a run is the carrier: its exact profile, no wait
    ref = given.replace(concentration=0.0)
    assert m.v_max(ref, par, w) == pytest.approx(pure, rel=1e-14)
    assert m.run_times(ref, tau, False)[0] == pytest.approx(0.25 * tau)
    from refsim.theory import start_relative_viscosity
    assert start_relative_viscosity(ref, 0.0) == 1.0 and start_relative_viscosity(given, 0.3) == 2.5


def test_start_mu_rel_is_validated(tmp_path, capsys):
    with pytest.raises(refsim.SceneError, match="init = suspension"):
        refsim.make_scene(method="sph", concentration=0.3, start_mu_rel=2.0)
    with pytest.raises(refsim.SceneError, match="start_mu_rel"):
        refsim.make_scene(method="sph", concentration=0.3, init="suspension", start_mu_rel=0.5)
    assert main(["run", "--method", "sph", "--concentration", "0.3", "--init", "suspension",
                 "--start-mu-rel", "nan", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_start_from_a_measured_mu_rel_agrees_with_the_papers_start(tmp_cache):
    """SPH, N = 1600, c = 0.3, seed 0: from the pure-fluid profile (the paper's start) and from the
    profile of mu_rel = 2.0 (about what N = 1600 measures), v_av over the same late window
    t = 2000-3000 agrees within 3 %.  (Compared over equal windows, not at each run's own steady stop:
    this seed keeps drifting by up to 15 % over 5 suspension viscous times as the disks rearrange
    across the channel, so two stopping times differ by more than either run's error bar says.)"""
    import numpy as np
    common = dict(method="sph", concentration=0.3, n_particles=1600, seed=0, time=3000.0)
    means = []
    for extra in ({}, {"init": "suspension", "start_mu_rel": 2.0}):
        r = refsim.run(**common, **extra)
        t, v = np.asarray(r.series["time"]), np.asarray(r.series["com_velocity"])
        means.append(float(v[t >= 2000.0].mean()))
    assert abs(means[0] / means[1] - 1) < 0.03


def test_transient_rule_is_validated(tmp_path):
    with pytest.raises(refsim.SceneError, match="assumed, measured"):
        refsim.make_scene(method="sph", concentration=0.3, transient="fitted")
    assert main(["run", "--method", "sph", "--concentration", "0.3", "--transient", "fitted",
                 "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()
    # the default keeps the behaviour of every saved run (a committed study stays done)
    assert refsim.make_scene(method="sph").transient == "assumed"


@pytest.mark.slow
def test_measured_transient_from_rest_is_the_slowest_viscous_mode(tmp_cache):
    """SPH from rest at c = 0 (N = 900): the mean velocity follows the start-up series of
    ``theory.startup_profile``, ``v_av(t) / v_inf = 1 - sum_odd k 96 / (pi k)^4 exp(-k^2 t / tau)``
    with ``tau = w^2 / (pi^2 nu)``.  The measured transient reads the slowest mode: its decay time
    tau within 3 % (the discrete SPH viscosity is within 1 % of nu) and its amplitude -96 / pi^4
    within 2 %, and so the end of the transient ``tau ln(96 / pi^4 / (rtol / 4))`` within -2..+6 %
    (the fit takes the latest end its interval of tau allows)."""
    r = refsim.run(method="sph", concentration=0.0, n_particles=900, init="rest", transient="measured")
    tr = r.transient
    tau = r.parameters["viscous_time"]
    assert tr["rule"] == "measured" and tr["reading"] == "confident"
    assert tr["tau"] == pytest.approx(tau, rel=0.03)
    assert tr["tau_ci"][0] <= tr["tau"] <= tr["tau_ci"][1]
    assert tr["amplitude"] == pytest.approx(-96 / math.pi ** 4, rel=0.02)
    exact = tau * math.log(96 / math.pi ** 4 / (0.25 * r.scene["rtol"]))
    assert 0.98 * exact <= tr["end"] <= 1.06 * exact
    assert r.steady_from_time >= tr["end"] - 1e-6 * tau
