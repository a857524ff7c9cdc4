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
