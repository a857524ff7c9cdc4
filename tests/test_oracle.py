"""The Stokes oracle (refsim.oracle): closed forms, symmetries, the 2D Einstein coefficient, and bad
input refused before any work."""
import json
import math

import numpy as np
import pytest

from refsim import oracle
from refsim.cli import main
from refsim.scene import SceneError

W = 60.0
R = 3.0            # R = w/20, the paper's radius ratio


def test_empty_channel_is_the_parabola():
    """c = 0: the flux of the plane Poiseuille flow (9), q = g w^3 / (12 nu), to 1e-4 on 240 cells
    across (the scheme's error is O(h^2): 2 / ny^2 relative, from the wall's mirror ghost)."""
    lay = oracle.Layout(np.zeros((0, 2)), R, W, W)
    fl = oracle.solve(lay, oracle.Grid(3, 240, W, W))
    exact = W ** 3 / 12.0
    assert abs(fl.q / exact - 1) < 1e-4
    assert abs(fl.q / exact - 1) > 1e-7           # the O(h^2) error is there: the test can tell
    assert abs(fl.mu_eff - 1.0) < 1e-4            # mu_eff (12) of the fluid is mu_f
    # the profile is the parabola at every u-face, shifted by the scheme's O(h^2) (h^2 / 2 here)
    y = (np.arange(240) + 0.5) * W / 240
    exact_u = 0.5 * y * (W - y)
    assert np.abs(fl.u[:, 0] - exact_u).max() < 2e-5 * exact_u.max()


def _layout(seed=3, c=0.2):
    from refsim.channel import place_disks
    n = int(round(c * W * W / (math.pi * R * R)))
    return oracle.Layout(place_disks(n, R, W, 0.15, 0.15, np.random.default_rng(seed)), R, W, W)


def test_mirror_and_shift():
    """A layout mirrored about the mid-plane gives the same mu_rel to 1e-8: the grid and the scheme are
    symmetric, so what remains is the linear solve's round-off, which grows with the condition number
    (the stream function's h^-4 times the cut cells' viscosity contrast): 1e-9 with a contrast of
    1e2, a few 1e-8 with the default 1e4 at 4 cells per radius and 1e-7 to 1e-6 at 8-16, three
    orders below the discretisation error.  Shifted along x by a fraction of a cell, to 1e-3 (the
    grid phase of the disk boundaries)."""
    lay = _layout()
    g = oracle.grid_for(lay, 4)
    a = oracle.solve(lay, g, viscosity_ratio=1e2).mu_eff
    assert abs(oracle.solve(lay.mirrored(), g, viscosity_ratio=1e2).mu_eff / a - 1) < 1e-8
    g = oracle.grid_for(lay, 8)
    a = oracle.solve(lay, g).mu_eff
    assert abs(oracle.solve(lay.mirrored(), g).mu_eff / a - 1) < 2e-6
    g = oracle.grid_for(lay, 10)
    a = oracle.solve(lay, g).mu_eff
    b = oracle.solve(lay.shifted(7.0 + 0.37 * g.hx), g).mu_eff
    assert 1e-7 < abs(b / a - 1) < 1e-3


def test_rigid_motion_of_free_disks():
    """Free disks move rigidly (their interior velocities are their U, Omega to round-off), feel no
    net lateral drift in a neutrally buoyant suspension beyond the grid's asymmetry, and the
    held ones do not move and resist more."""
    lay = oracle.Layout(_layout().centres, R, W, W, density_ratio=1.0)
    g = oracle.grid_for(lay, 6)
    fl = oracle.solve(lay, g)
    # u-faces wholly inside disk k: u = U - Omega (y - y_c)
    k = 0
    xc, yc = lay.centres[k]
    y = (np.arange(g.ny) + 0.5) * g.hy
    x = np.arange(g.nx) * g.hx
    dx = x[None, :] - xc
    dx -= W * np.rint(dx / W)
    inside = np.hypot(dx, y[:, None] - yc) < R - 2 * g.hy
    assert inside.sum() > 20
    want = fl.U[k, 0] - fl.omega[k] * (y[:, None] - yc)
    assert np.allclose(fl.u[inside], np.broadcast_to(want, fl.u.shape)[inside], rtol=1e-9, atol=1e-9 * abs(fl.U[k, 0]))
    held = oracle.solve(lay, g, fixed=True)
    assert np.all(held.U == 0) and np.all(held.omega == 0)
    assert held.mu_eff > 1.5 * fl.mu_eff


@pytest.mark.slow
def test_single_disk_einstein_coefficient():
    """One disk of R = w/20 in a box L = w (c = pi/400), neutrally buoyant.  At the height where the
    local shear rate squared equals its channel mean, y = (1/2 - 1/sqrt 12) w, (mu_rel - 1)/c is the
    2D Einstein coefficient 2 of (1) plus the walls' and periodic images' correction: 2.16 +- 0.01
    here (8 % above 2; measured, the test's band is 2.10-2.25).  At mid-height the shear rate vanishes
    and so does the disk's effect, to O(c): (mu_rel - 1)/c < 0.05."""
    y0 = (0.5 - 1 / math.sqrt(12)) * W
    lay = oracle.Layout([[30.3, y0]], R, W, W, density_ratio=1.0)
    res = oracle.mu_rel(lay, levels=(8, 12, 16))
    coef = (res.mu_rel - 1) / lay.concentration
    assert 2.10 < coef < 2.25
    mid = oracle.mu_rel(oracle.Layout([[30.3, W / 2]], R, W, W, density_ratio=1.0), levels=(8, 12, 16))
    assert abs(mid.mu_rel - 1) / lay.concentration < 0.05


def test_harmonic_from_below_arithmetic_from_above():
    """The two cut-cell averagings bracket the answer and close in as the grid is refined."""
    lay = _layout(seed=5, c=0.15)
    gaps = []
    for k in (4, 8):
        g = oracle.grid_for(lay, k)
        h = oracle.solve(lay, g).mu_eff
        a = oracle.solve(lay, g, averaging="arithmetic").mu_eff
        assert h < a
        gaps.append(a - h)
    assert gaps[1] < 0.7 * gaps[0]


def test_extrapolate_recovers_a_first_order_sequence():
    h = np.array([0.5, 0.25, 0.2, 0.125])
    q0, A, scatter = oracle.extrapolate(h, 2.2 - 0.3 * h)
    assert abs(q0 - 2.2) < 1e-12 and abs(A + 0.3) < 1e-12 and scatter < 1e-12


def test_layout_csv_round_trip(tmp_path):
    lay = _layout()
    p = tmp_path / "lay.csv"
    oracle.write_layout_csv(lay, p)
    back = oracle.read_layout_csv(p, width=W, length=W, radius=R)
    assert np.array_equal(back.centres, lay.centres)


@pytest.mark.parametrize("rows, words", [
    (["0,30", "4,30"], "overlap"),
    (["10,1"], "from both walls"),
    (["nan,30"], "NaN"),
    ([], "empty"),
    (["1,2,3"], "two numbers"),
    (["a,b"], "two numbers"),
])
def test_bad_layouts_exit_2(tmp_path, capsys, rows, words):
    p = tmp_path / "bad.csv"
    p.write_text("" if rows == [] else "x,y\n" + "\n".join(rows) + "\n")
    code = main(["oracle", "--layout", str(p), "--width", "60", "--radius", "3"])
    err = capsys.readouterr().err
    assert code == 2 and words in err and len(err.strip().splitlines()) == 1


def test_a_million_disks_refused_before_the_work(tmp_path, capsys):
    p = tmp_path / "big.csv"
    p.write_text("x,y\n" + "1,30\n" * 1_000_000)
    code = main(["oracle", "--layout", str(p), "--width", "60", "--radius", "3"])
    assert code == 2 and "at most" in capsys.readouterr().err


@pytest.mark.parametrize("args, words", [
    (["--width", "60"], "--radius"),
    (["--width", "60", "--radius", "-1"], "radius"),
    (["--width", "60", "--radius", "40"], "fits between the walls"),
    (["--width", "60", "--radius", "3", "--levels", "4,8"], "three"),
    (["--width", "60", "--radius", "3", "--levels", "16,40,64,64"], "three different"),
    (["--width", "60", "--radius", "3", "--at", "5"], "--at"),
    (["--width", "60", "--radius", "3", "--bond-gap", "-1"], "bond_gap"),
    (["--width", "60", "--radius", "3", "--radius-offset", "-4"], "radius_offset"),
])
def test_bad_options_exit_2(tmp_path, capsys, args, words):
    p = tmp_path / "ok.csv"
    p.write_text("x,y\n30,30\n")
    code = main(["oracle", "--layout", str(p), *args])
    err = capsys.readouterr().err
    assert code == 2 and words in err


def test_cli_json(tmp_path, capsys):
    """`refsim oracle --layout` prints mu_rel with its error and writes it with the layout, the flux
    and each disk's motion; the neutrally buoyant disk at mid-height barely changes mu_eff."""
    p = tmp_path / "one.csv"
    p.write_text("x,y\n30,30\n")
    out = tmp_path / "o.json"
    code = main(["oracle", "--layout", str(p), "--width", "60", "--radius", "3", "--density-ratio", "1",
                 "--levels", "3,4,6", "--json", str(out), "--quiet"])
    assert code == 0
    d = json.loads(out.read_text())
    assert abs(d["mu_rel"] - 1) < 1e-3 and d["n_disks"] == 1 and len(d["disk_velocity"]) == 1
    assert d["centres"] == [[30.0, 30.0]] and d["flux"] > 0
    assert "mu_rel = " in capsys.readouterr().out


def test_run_folder_layout(tmp_path):
    """`refsim oracle RUN_DIR` takes the run's own t = 0 disks (the method's placement) and geometry."""
    from refsim import make_scene
    from refsim.api import run
    out = tmp_path / "r"
    sc = make_scene(method="pd", concentration=0.15, n_particles=1600, steps=2, seed=4)
    run(sc, out=out)
    lay = oracle.layout_from_run(out)
    assert len(lay.centres) >= 1 and abs(lay.width - json.loads((out / "result.json").read_text())["channel_width"]) < 1e-12
    assert 0.1 < lay.concentration < 0.2
    assert main(["oracle", str(out), "--levels", "2,3,4", "--quiet"]) == 0
    with pytest.raises(SceneError, match="checkpoint"):
        oracle.layout_from_run(out, at=3.0)


def test_bonded_pair_and_grown_radius():
    """The mechanism experiments: two disks bonded into one rigid body dissipate more than the free
    pair (their relative motion is gone), and a larger hydrodynamic radius raises mu_rel; grown disks
    that overlap are one body; a user's layout of overlapping disks is refused, a run's is solved
    with them bonded."""
    lay = oracle.Layout([[20.0, 20.0], [26.2, 20.0]], R, W, W, density_ratio=1.0)     # gap 0.2
    g = oracle.grid_for(lay, 6)
    free = oracle.solve(lay, g).mu_eff
    bonded = oracle.solve(lay, g, bond_gap=0.3)
    assert bonded.mu_eff > free
    assert abs(bonded.omega[0] - bonded.omega[1]) < 1e-9 * abs(bonded.omega[0])        # one body: one spin
    assert oracle.solve(lay, g, bond_gap=0.4, radius_offset=0.2).mu_eff > bonded.mu_eff
    assert oracle.solve(lay, g, radius_offset=0.2).mu_eff == oracle.solve(lay, g, bond_gap=0.4,
                                                                          radius_offset=0.2).mu_eff
    with pytest.raises(SceneError, match="overlap"):
        oracle.Layout([[20.0, 20.0], [25.9, 20.0]], R, W, W)
    run_like = oracle.Layout([[20.0, 20.0], [25.9, 20.0]], R, W, W, density_ratio=1.0, overlaps_allowed=True)
    assert list(oracle.clusters(run_like)) == [0, 0]
    assert oracle.solve(run_like, g).mu_eff > free


@pytest.mark.slow
def test_convergence_on_the_study_layout():
    """The resolution study's seed-0 layout at R/a = 10, c = 0.3 (38 disks, R = w/20, its t = 0 layout
    after SPH's equilibration; committed as tests/data/oracle_ra10_c03_s0.csv): the harmonic
    averaging rises with the mesh (every level below the extrapolation), the six-level fit in h
    gives 2.1953 with an error (its correction to the finest level) of 0.23 % <= 0.3 %, and the
    arithmetic averaging on the finest grid lies above it (2.292, the bracket)."""
    from pathlib import Path
    p = Path(__file__).parent / "data" / "oracle_ra10_c03_s0.csv"
    lay = oracle.read_layout_csv(p, width=W, length=W, radius=R)
    res = oracle.mu_rel(lay, bracket=True)
    assert len(lay.centres) == 38
    assert res.mu_rel == pytest.approx(2.1953, abs=2e-3)
    assert res.error / res.mu_rel <= 3e-3
    assert all(r["mu_rel"] < res.mu_rel for r in res.levels)
    assert res.mu_rel < res.upper < 2.30
    assert res.peak_rss_mb < 3000


def test_committed_band_feeds_figure_6():
    """refsim/data/oracle_band.json (studies/oracle/band.py 30 1000: per concentration 30 layouts
    extrapolated in the mesh and 1000 on the control variate's mesh) is what `refsim reproduce fig6`
    draws: six concentrations, each with a standard error across layouts of at most 0.5 % (the issue's
    bound), mu_rel rising with c from the 2D Einstein value at c = 0.05 (1.093 against 1 + 2c = 1.094)
    to 2.013 at c = 0.3, below the fit (34)'s 2.355 there."""
    from refsim.reproduce import _oracle_band
    from refsim.theory import einstein, fit34
    pts = oracle.band()
    assert [round(p["concentration"], 2) for p in pts] == [0.05, 0.1, 0.15, 0.2, 0.25, 0.3]
    assert all(p["n"] >= 30 and p["n_coarse"] >= 1000 and 0 < p["stderr"] <= 0.005 * p["mu_rel"] for p in pts)
    assert all(abs(p["fine_mean"] - p["mu_rel"]) < 3 * p["fine_stderr"] for p in pts)    # the plain mean agrees
    mu = [p["mu_rel"] for p in pts]
    assert all(b > a for a, b in zip(mu, mu[1:]))
    assert abs(mu[0] - float(einstein(pts[0]["c_placed"], dim=2))) < 3 * pts[0]["stderr"]
    assert mu[-1] < float(fit34(pts[-1]["c_placed"])) - 5 * pts[-1]["stderr"]
    label, c, m, err = _oracle_band(None)
    assert len(c) == 6 and "layouts" in label


def test_control_variate_mean_is_unbiased_and_its_error_is_honest():
    """The band's estimator (:func:`refsim.oracle.control_variate_mean`) on a synthetic population
    where the cheap value tracks the fine one as R/h = 8 tracks the extrapolated mu_rel (fine =
    coarse + offset + small noise): over 2000 repetitions its mean is the population's to 3 standard
    errors, the spread of its values equals the standard error it reports (within 10 %), and that is
    at least 4x below the plain mean of the n fine values."""
    rng = np.random.default_rng(7)
    n, N, reps = 30, 1000, 2000
    est, se, plain = [], [], []
    for _ in range(reps):
        coarse = 2.0 + 0.19 * rng.standard_normal(N)
        fine = coarse[:n] + 0.035 + 0.015 * rng.standard_normal(n) + 0.05 * (coarse[:n] - 2.0)
        m, s = oracle.control_variate_mean(fine, coarse[:n], coarse)
        est.append(m), se.append(s), plain.append(fine.mean())
    est, se = np.array(est), np.array(se)
    truth = 2.035                                      # E[fine] = 2 + 0.035
    assert abs(est.mean() - truth) < 3 * est.std() / np.sqrt(reps)
    assert est.std() == pytest.approx(se.mean(), rel=0.10)
    assert np.std(plain) > 4 * est.std()
    with pytest.raises(ValueError, match="first n"):
        oracle.control_variate_mean([1.0, 2.0], [1.0, 2.0], [2.0, 1.0, 3.0])
    with pytest.raises(ValueError, match="need n >= 2"):
        oracle.control_variate_mean([1.0], [1.0], [1.0, 2.0])
