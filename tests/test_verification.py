"""The verification suite's own guards (issue 19): fast tests that fail when a physics line or a
documented contract is wrong, not only when the code crashes.

Each test kills one of the mutations that the rest of the fast suite let through (see
docs/verification.md, which also records how each was checked by hand with the mutation applied):

* the until-steady stopping rule compares the standard error with ``rtol * |v_av|``
  (``refsim/runner.py``): :func:`test_steady_stop_reports_an_error_within_rtol_of_v_av`;
* the uniform-disk moment of inertia ``m_p R^2 / 2`` (``refsim/channel.py``) and the torque ->
  angular acceleration of eq. (15) (``refsim/rigid.py``): :func:`test_disk_inertia_is_the_uniform_disk`,
  :func:`test_free_disk_in_shear_spins_up_with_the_time_constant_of_its_inertia`;
* the blocking error ``sqrt(s_k^2 / (n_k - 1))`` (``refsim/analysis.py``):
  :func:`test_blocking_error_of_white_noise_is_unbiased`,
  :func:`test_blocking_error_of_a_too_short_ar1_series_matches_the_two_block_closed_form`;
* mu_eff (12) as the runner reports it: :func:`test_sph_c0_mu_eff_equals_the_prescribed_viscosity`;
* every key documented in docs/user-guide.md is in ``result.json`` and finite:
  :func:`test_result_json_has_every_documented_key_finite`.

Each runs in well under a second or two; tolerances and the measured values are stated per test.
"""
import json
import re
from pathlib import Path

import numpy as np
import pytest

from refsim.runner import run_method

import refsim
import toys
from refsim import analysis
from refsim.channel import build_channel
from refsim.interfaces import ForceModel
from refsim.simulation import LeapFrog, Simulation
from refsim.state import PROPPANT

DOCS = Path(__file__).resolve().parents[1] / "docs"


# --------------------------------------------------------------------------- stopping rule
class Toy(toys.Toy):
    """The toy channel of tests/toys.py: N = 400, c = 0.1, seed 3 flows at v_av ~ 0.05, so ``rtol`` and
    ``rtol |v_av|`` differ by a factor 20, and its noise cannot reach 0.5 % within max_time = 50."""
    info_extra = {"relaxation_time": None}      # no slow-mode floor: the stopping rule is tested alone


@pytest.mark.parametrize("rtol,steady", [(0.005, False), (0.05, True), (0.5, True)])
def test_steady_stop_reports_an_error_within_rtol_of_v_av(rtol, steady):
    """The documented rule (docs/user-guide.md, scene field ``rtol``): "stop once the standard
    error of v_av is below rtol * |v_av|".  A run that stops at steady state reports
    v_av_stderr <= rtol |v_av|, and its message quotes that relative error; a run that cannot
    reach it says so at max_time.

    Measured (toy, N = 400, c = 0.1, seed 3, max_time 50): rtol 0.005 runs to t = 50.02 and
    reports 2.14 % ("reached max_time before the asked accuracy"); rtol 0.05 stops at
    t = 34.63 with 4.23 %; rtol 0.5 at t = 26.93 with 5.97 %.  Comparing the error with rtol
    itself (v_av = 0.052, so an absolute error of 0.0022 passes 0.005) stops the rtol = 0.005
    run at t = 34.6 claiming "0.0423 <= rtol 0.005".
    """
    sc = refsim.validate(refsim.Scene(method="toy", concentration=0.1, n_particles=400, seed=3,
                                      until_steady=True, rtol=rtol, max_time=50.0))
    r = run_method(Toy(), sc)
    rel = r.v_av_stderr / abs(r.v_av)
    assert np.isfinite(rel) and rel > 0
    if r.stopped_because.startswith("steady state"):
        assert r.v_av_stderr <= rtol * abs(r.v_av)
        quoted = float(re.search(r"relative standard error ([0-9.eE+-]+) <=", r.stopped_because).group(1))
        assert quoted == pytest.approx(rel, rel=5e-3)          # the message quotes the reported error
        assert r.time < 50.0
    else:
        assert r.stopped_because == "reached max_time before the asked accuracy"
        assert r.time >= 50.0 - r.dt
    # the case is not vacuous: the loose tolerances stop at steady state, the tight one cannot
    assert r.stopped_because.startswith("steady state") == steady


# --------------------------------------------------------------------------- rigid disks (15)
def _one_disk(v_max=0.0, radius_ratio=0.2):
    """A channel at N = 400 (a = 3, m = 9, rho_f = 1) with one disk of R = 12 = 4 a in the middle."""
    a, m = 3.0, 9.0
    ch = build_channel(n_particles=400, concentration=0.0, spacing=a, member_spacing=a, mass=m,
                       rng=np.random.default_rng(0), radius_ratio=radius_ratio, proppant=[(30.0, 30.0)])
    return ch, a, m


def test_disk_inertia_is_the_uniform_disk():
    """Theta_p of eq. (15) is the uniform disk's m_p R^2 / 2 with m_p = rho_p pi R^2,
    rho_p = density_ratio * rho_f: the solid disk the members stand for.  (The members'
    own sum (m_p / k) |r_k|^2 is not it: their mass sits on two rings, 1.22 Theta_p at
    R = 4 a as here, 0.875 Theta_p at R = 2 a, the N = 1600 disks.)"""
    ch, a, m = _one_disk()
    b = ch.bodies
    R = 0.2 * ch.w
    m_p = 2.0 * (m / a ** 2) * np.pi * R ** 2
    assert b.radius[0] == pytest.approx(R, rel=1e-15)
    assert b.mass[0] == pytest.approx(m_p, rel=1e-14)
    assert b.inertia[0] == pytest.approx(0.5 * m_p * R ** 2, rel=1e-14)
    assert ch.state.m[b.members].sum() == pytest.approx(m_p, rel=1e-12)


class ShearDrag(ForceModel):
    """A model fluid in simple shear u = (gdot (y - y_c), 0) dragging each proppant member with
    F_k = -gamma (v_k - u(x_k)) (pair-free: a per-particle force, so pairs and sel are unused).

    For a disk at rest at y_c whose members lie on rings of >= 3 equally spaced points, the
    net force vanishes and the torque is T = -gamma sum|r_k|^2 (omega + gdot / 2): the disk
    spins up to half the vorticity, omega -> -gdot / 2, as exp(-t / tau) with
    tau = Theta_p / (gamma sum |r_k|^2).
    """
    name = "shear-drag"
    cutoff = 0.01
    kinds = ((PROPPANT, PROPPANT),)

    def __init__(self, bodies, gamma, gdot, y_c):
        self.bodies, self.gamma, self.gdot, self.y_c = bodies, gamma, gdot, y_c

    def add_forces(self, state, pairs, sel):
        k = self.bodies.members
        u = np.column_stack([self.gdot * (state.x[k, 1] - self.y_c), np.zeros(len(k))])
        state.f[k] += -self.gamma * (state.v[k] - u)
        return 0.0


def test_free_disk_in_shear_spins_up_with_the_time_constant_of_its_inertia():
    """Eq. (15) end to end (members' forces -> torque -> omega through the leap-frog): a disk
    released at rest in shear relaxes to omega = -gdot/2 with the time constant
    tau = (m_p R^2 / 2) / (gamma sum |r_k|^2) implied by the uniform-disk inertia, and stays put.

    dt = tau / 200.  Measured: omega(t) / omega_exact(t) - 1 = 1.9e-3, 1.5e-3, 3.9e-4 at
    t = tau/2, tau, 3 tau, halving with dt (first order: the first half-kick of a step uses the
    force from the previous half-step velocities); asserted 3e-3.  An inertia twice as large
    gives omega(tau) = 0.39 instead of 0.63 of the final value.
    """
    ch, a, m = _one_disk()
    b = ch.bodies
    R = 0.2 * ch.w
    m_p = 2.0 * (m / a ** 2) * np.pi * R ** 2
    theta = 0.5 * m_p * R ** 2
    sum_r2 = float(np.sum(b.offsets ** 2))
    gamma, gdot = 1.0, 1e-3
    tau = theta / (gamma * sum_r2)
    dt = tau / 200.0
    sim = Simulation(ch.state, ch.box, [ShearDrag(b, gamma, gdot, 30.0)], LeapFrog(dt), bodies=b)
    pos0 = b.pos.copy()
    t = 0.0
    for t_check in (0.5 * tau, tau, 3.0 * tau):
        k = int(round((t_check - t) / dt))
        sim.run(k)
        t += k * dt
        exact = -0.5 * gdot * (1.0 - np.exp(-t / tau))
        assert b.omega[0] == pytest.approx(exact, rel=3e-3)
    np.testing.assert_allclose(b.pos, pos0, atol=1e-9 * R)
    np.testing.assert_allclose(b.vel, 0.0, atol=1e-12 * gdot * R)
    # the members move with the body: v_k = omega z x r_k
    arm = b.arms()
    v = ch.state.v[b.members]
    np.testing.assert_allclose(v, b.omega[0] * np.column_stack([-arm[:, 1], arm[:, 0]]), atol=1e-15)


# --------------------------------------------------------------------------- blocking error
def _ar1(rng, n_series, n, phi):
    """n_series stationary AR(1) series of length n with unit innovations
    (marginal variance 1 / (1 - phi^2))."""
    e = rng.normal(size=(n_series, n))
    x = np.empty_like(e)
    x[:, 0] = e[:, 0] / np.sqrt(1.0 - phi ** 2)
    for t in range(1, n):
        x[:, t] = phi * x[:, t - 1] + e[:, t]
    return x


def _var_of_mean(m, phi):
    """Closed form: variance of the mean of m consecutive AR(1) samples (unit innovations),
    gamma_0 / m^2 (m + 2 sum_{h=1}^{m-1} (m - h) phi^h), gamma_0 = 1 / (1 - phi^2)."""
    h = np.arange(1, m)
    return (m + 2.0 * np.sum((m - h) * phi ** h)) / (m * m * (1.0 - phi ** 2))


@pytest.mark.parametrize("n", [16, 32])
def test_blocking_error_of_white_noise_is_unbiased(n):
    """For white noise (AR(1) with phi = 0) every blocking level is unbiased for the variance of
    the mean: E[s_k^2 / (n_k - 1)] = sigma^2 / n exactly, whichever level the plateau rule
    picks.  At n = 16, 32 the rule picks 2-8 blocks, where n_k - 1 against n_k matters
    (x 0.67 and x 0.80 in the variance).

    4000 series, seed 19.  Measured mean(stderr^2) n / sigma^2 = 0.977 (n = 16) and 0.984
    (n = 32); 0.977-1.019 and 0.984-0.998 over four seeds; its sampling error is 2 % (n = 16),
    1.4 % (n = 32); asserted within 6 % of 1.
    """
    rng = np.random.default_rng(19)
    x = rng.normal(size=(4000, n))
    se2 = np.array([analysis.block_average(row).stderr ** 2 for row in x])
    assert np.mean(se2) * n == pytest.approx(1.0, abs=0.06)


def test_blocking_error_of_a_too_short_ar1_series_matches_the_two_block_closed_form():
    """AR(1), phi = 0.99, n = 256 samples (the case of issue 19): the correlation time
    (1 + phi) / (1 - phi) = 199 is as long as the series, every level fails the plateau
    criterion and :func:`refsim.analysis.block_average` falls back to its last level, two
    blocks of 128 (in 88 % of the series; 12 % stop at four blocks).  The two-block estimator
    (B_1 - B_2)^2 / 4 has the closed-form expectation V(128) - V(256) (V(m) the variance of an
    m-sample mean, :func:`_var_of_mean`); blocking with n_k instead of n_k - 1 gives half of it.

    4000 series, seed 19.  Measured mean(stderr^2) / (V(128) - V(256)) = 1.019 (0.950-1.019
    over four seeds; sampling error 2.3 %); asserted within [0.88, 1.12].  Against the true
    variance of the mean V(256) the error bar is 0.61x (0.59-0.61): the documented limitation
    ("the series is too short for its correlation time") that the runner's slow-mode floor
    exists for; asserted below 0.7x.
    """
    n, phi = 256, 0.99
    x = _ar1(np.random.default_rng(19), 4000, n, phi)
    se2 = np.array([analysis.block_average(row).stderr ** 2 for row in x])
    two_block = _var_of_mean(n // 2, phi) - _var_of_mean(n, phi)
    assert 0.88 <= np.mean(se2) / two_block <= 1.12
    assert np.sqrt(np.mean(se2) / _var_of_mean(n, phi)) < 0.7


# --------------------------------------------------------------------------- mu_eff (12), result keys
def test_sph_c0_mu_eff_equals_the_prescribed_viscosity(tmp_cache):
    """SPH at c = 0 from the exact Poiseuille profile, N = 400 (20 particles across), run for
    about one viscous time w^2 / (pi^2 nu) = 864: the reported ``res.mu_eff`` (12),
    f_p w^2 / (12 v_av), equals the prescribed mu = nu rho_f = 0.4225 (docs/user-guide.md).
    Measured: mu_eff / mu0 - 1 = -0.24 % (N = 1600 steps, 0.8 s); asserted within 1 %."""
    res = refsim.run(method="sph", n_particles=400, time=900.0)
    par = res.parameters
    assert par["mu0"] == pytest.approx(0.4225 * 1.0, rel=1e-3)    # nu rho_f of the docs
    assert res.time >= par["viscous_time"]
    assert res.mu_eff == pytest.approx(par["mu0"], rel=0.01)
    assert res.mu_eff_stderr < 0.01 * res.mu_eff


def _documented_result_keys():
    """The keys of the table under "### `DIR/result.json`" in docs/user-guide.md."""
    text = (DOCS / "user-guide.md").read_text()
    section = text.split("### `DIR/result.json`", 1)[1].split("\n### ", 1)[0]
    keys = []
    for line in section.splitlines():
        if line.startswith("| `"):
            first_cell = line.split("|")[1]
            keys += re.findall(r"`([a-z_]+)`", first_cell)
    return keys


def _finite(value):
    if isinstance(value, bool) or isinstance(value, str):
        return True
    if value is None:
        return False
    if isinstance(value, (int, float)):
        return bool(np.isfinite(value))
    if isinstance(value, list):
        return all(_finite(v) for v in value)
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    return True


@pytest.mark.parametrize("kw", [
    dict(method="sph", n_particles=400, steps=400),
    dict(method="pd", n_particles=961, concentration=0.1, steps=300),
], ids=["sph-c0", "pd-c0.1"])
def test_result_json_has_every_documented_key_finite(kw, tmp_cache, tmp_path):
    """Every key the user guide documents for ``result.json`` is written, and none is null
    (``null`` is how a non-finite number is written): ``hydrodynamic_width``, ``v_max``,
    ``mu_eff_stderr``, every entry of ``profile`` (with >= 2 profile blocks), ``parameters``...
    Only ``snapshots`` and ``frames`` are documented as conditional (the runs ask for both), and ``scene`` holds
    null for the fields left unset; it must hold every field and repeat the run's scene.
    ``arrays.npz`` holds its documented arrays.  The widths are physical: within 15 % of w
    (measured: SPH at c = 0 after 400 steps 0.06 % above w, PD at c = 0.1 after 300 steps 1.5 %)."""
    out = tmp_path / "run"
    refsim.run(**kw, profile_every=100, snapshots_every=100, out=out)
    d = json.loads((out / "result.json").read_text())
    keys = _documented_result_keys()
    assert len(keys) >= 30 and "hydrodynamic_width" in keys and "mu_eff" in keys
    missing = [k for k in keys if k not in d]
    assert not missing, f"documented but not in result.json: {missing}"
    not_finite = [k for k in keys if k != "scene" and not _finite(d[k])]
    assert not not_finite, f"null or non-finite in result.json: {not_finite}"
    assert d["hydrodynamic_width"] == pytest.approx(d["channel_width"], rel=0.15)
    assert d["snapshots"] and set(d["profile"]) == {"y", "v", "v_stderr"}
    assert d["frames"]["count"] == d["steps"] // 100 and (out / d["frames"]["file"]).is_file()
    # "the validated scene (every field), so the run can be repeated" (unset fields are null)
    assert set(d["scene"]) == set(refsim.Scene.__dataclass_fields__)
    assert refsim.validate(refsim.Scene(**d["scene"])) == refsim.validate(refsim.Scene(**kw, profile_every=100,
                                                                                    snapshots_every=100))
    with np.load(out / "arrays.npz") as z:
        need = {"time", "com_velocity", "profile_y", "profile_v"} | (
            {"proppant_spread"} if d["n_proppant"] else set())
        assert need <= set(z.files)
        t = z["time"]
        every = int(round(t[0] / d["dt"]))          # one sample every `every` steps (PD: 4, SPH: 1)
        assert len(t) == len(z["com_velocity"]) == d["steps"] // every
        np.testing.assert_allclose(t, every * d["dt"] * np.arange(1, len(t) + 1), rtol=1e-9)
        assert t[-1] == pytest.approx(d["time"], rel=1e-9)
        assert np.all(np.isfinite(z["com_velocity"]))


# --------------------------------------------------------------------------- mutmut survivors
# Mutants of refsim/analysis.py and refsim/theory.py that survived the first mutmut run
# (docs/verification.md lists each with its triage); every test below kills some of them.
def _sokal_tau_direct(x, c=5.0):
    """Sokal's windowed tau by direct O(n^2) sums, straight from the docstring of
    :func:`refsim.analysis.integrated_autocorrelation_time` (no FFT)."""
    d = np.asarray(x, float) - np.mean(x)
    n = len(d)
    acf = np.array([np.dot(d[: n - t], d[t:]) for t in range(n)])
    taus = 1.0 + 2.0 * np.concatenate([[0.0], np.cumsum(acf[1:] / acf[0])])
    for W in range(n):
        if W >= c * taus[W]:
            return taus[W]
    return taus[-1]


@pytest.mark.parametrize("n,phi,offset,c", [
    (300, 0.5, 5.0, 5.0),      # a series with a mean: the mean is taken off before correlating
    (300, 0.5, 0.0, 0.5),      # any c > 0 is allowed
    (257, 0.8, -2.0, 5.0),     # odd length
    (12, 0.99, 1.0, 5.0),      # short and strongly correlated
    (40, 0.0, 1.0, 50.0),      # no window W <= n - 1 reaches c tau(W): the last tau(n - 1) is returned
])
def test_integrated_autocorrelation_time_equals_the_direct_sums(n, phi, offset, c):
    """The FFT estimator equals the documented definition evaluated by direct sums (linear,
    not circular, correlation; biased estimator; Sokal's window W >= c tau(W) with c = 5 by
    default), to 1e-9 relative."""
    x = _ar1(np.random.default_rng(n), 1, n, phi)[0] + offset
    kw = {} if c == 5.0 else {"c": c}
    assert analysis.integrated_autocorrelation_time(x, **kw) == pytest.approx(_sokal_tau_direct(x, c), rel=1e-9,
                                                                               abs=1e-12)


def test_integrated_autocorrelation_time_edge_cases():
    """A constant series has no autocorrelation time (NaN, without a 0/0 warning); c must be > 0."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.isnan(analysis.integrated_autocorrelation_time(np.full(50, 2.5)))
    x = np.random.default_rng(0).normal(size=64)
    with pytest.raises(ValueError, match="c must be > 0"):
        analysis.integrated_autocorrelation_time(x, c=0.0)


def test_deviation_from_parabola_same_max_in_a_channel_of_width_w():
    """P(y) = max(v) (1 - (2y/w)^2) with y from the centre line: 0 for that parabola at any w;
    for a plug v = 1 the deviation is RMS((2y/w)^2) over the points.  w and max(v) must be > 0."""
    w = 3.0
    y = np.linspace(-w / 2, w / 2, 21)
    assert analysis.deviation_from_parabola_same_max(y, 2.0 * (1 - (2 * y / w) ** 2), w) == pytest.approx(0.0, abs=1e-15)
    plug = np.ones_like(y)
    assert analysis.deviation_from_parabola_same_max(y, plug, w) == pytest.approx(
        np.sqrt(np.mean((2 * y / w) ** 4)), rel=1e-12)
    with pytest.raises(ValueError):
        analysis.deviation_from_parabola_same_max(y, plug, 0.0)
    with pytest.raises(ValueError):
        analysis.deviation_from_parabola_same_max(y, np.zeros_like(y), w)


def test_relative_viscosity_scalars_arrays_and_bounds():
    """Scalars give Python floats, arrays give arrays element by element; mu, mu0 must be > 0,
    the errors >= 0 (zero errors allowed)."""
    r, e = analysis.relative_viscosity(2.0, 0.1, 1.0, 0.05)
    assert type(r) is float and type(e) is float
    assert r == 2.0 and e == pytest.approx(2.0 * np.hypot(0.05, 0.05), rel=1e-15)
    ra, ea = analysis.relative_viscosity([2.0, 3.0], [0.1, 0.0], [1.0, 1.5], [0.05, 0.0])
    assert isinstance(ra, np.ndarray) and ra.shape == (2,)
    np.testing.assert_allclose(ra, [2.0, 2.0], rtol=1e-15)
    np.testing.assert_allclose(ea, [2.0 * np.hypot(0.05, 0.05), 0.0], rtol=1e-15)
    for bad, rule in ((dict(mu=0.0), "> 0"), (dict(mu0=0.0), "> 0"), (dict(mu_err=-1e-3), ">= 0"),
                      (dict(mu0_err=-1e-3), ">= 0")):
        kw = dict(mu=2.0, mu_err=0.1, mu0=1.0, mu0_err=0.05) | bad
        with pytest.raises(ValueError, match=rf"^{next(iter(bad))} must be {rule}, got"):
            analysis.relative_viscosity(**kw)


def test_suspension_density_without_proppant_or_without_fluid():
    """(33): rho_s = (m N_f + m_p N_p) / w^2, also at N_p = 0 (c = 0) and N_f = 0."""
    from refsim import theory
    assert float(theory.suspension_density(0.09, 400, 1.0, 0, 6.0)) == pytest.approx(0.09 * 400 / 36, rel=1e-15)
    assert float(theory.suspension_density(0.09, 0, 1.5, 4, 6.0)) == pytest.approx(6.0 / 36, rel=1e-15)


def test_startup_profile_with_one_term_and_bad_term_counts():
    """One series term is allowed and is the k = 0 term of the documented series;
    n_terms must be an integer >= 1."""
    from refsim import theory
    w, g, nu, y, t = 2.0, 0.3, 0.7, 0.4, 0.5
    lam = np.pi / w
    expect = g / (2 * nu) * (w * w / 4 - y * y) - 4 * g * w * w / (nu * np.pi ** 3) * np.cos(lam * y) * np.exp(-nu * lam * lam * t)
    assert float(theory.startup_profile(y, t, w, g, nu, n_terms=1)) == pytest.approx(expect, rel=1e-13)
    for bad in (0, 1.5):
        with pytest.raises(ValueError, match="n_terms"):
            theory.startup_profile(y, t, w, g, nu, n_terms=bad)


_THEORY_ARGS = [
    ("v_max", dict(f_p=1.0, w=2.0, M=0.5, n=1.0)),
    ("v_average", dict(f_p=1.0, w=2.0, M=0.5, n=1.0)),
    ("poiseuille_profile", dict(y=0.1, w=2.0, f_p=1.0, M=0.5, n=1.0)),
    ("generalized_consistency", dict(M=0.5, n=1.0, w=2.0)),
    ("power_law_intercept", dict(M=0.5, n=1.0, w=2.0)),
    ("consistency_from_fit", dict(A=1.0, w=2.0, C=0.1)),
    ("effective_viscosity", dict(f_p=1.0, w=2.0, v_av=0.3)),
    ("einstein", dict(c=0.1)),
    ("fit34", dict(c=0.1)),
    ("suspension_density", dict(m=0.09, n_fluid=10, m_p=1.0, n_proppant=2, w=6.0)),
    ("reynolds", dict(rho=1.0, g=1e-3, w=60.0, mu=0.4)),
    ("startup_profile", dict(t=1.0, w=2.0, g=0.3, nu=0.7, y=0.1)),
    ("scale_pd", dict(a=0.3, m=0.09, f=0.3, g=1e-3, n0=4e4, n1=1600)),
    ("scale_sph", dict(a=0.3, m=0.09, n0=4e4, n1=1600)),
    ("pd_viscosity_scale", dict(n0=4e4, n1=1600)),
    ("sound_speed", dict(f=0.3, a=0.3, m=0.09)),
    ("t_star", dict(m=0.09, a=0.3, f=0.3)),
]


@pytest.mark.parametrize("func,kw", _THEORY_ARGS, ids=[f for f, _ in _THEORY_ARGS])
def test_theory_errors_name_the_offending_argument(func, kw):
    """Every closed form of refsim.theory refuses an argument outside its documented range
    (> 0; c in [0, 1]; counts and t >= 0) with a ValueError that starts with that argument's
    name (the scene-level rule "one message naming the field", one level down)."""
    from refsim import theory
    f = getattr(theory, func)
    f(**kw)                                            # the valid arguments pass
    checked = [k for k in kw if not (func in ("poiseuille_profile", "startup_profile") and k == "y")
               and not (func == "consistency_from_fit" and k == "C")]
    for k in checked:
        with pytest.raises(ValueError, match=rf"^{re.escape(k)} must (be > 0|lie in)"):
            f(**(kw | {k: -1.0}))


def test_fit_parabola_covariance_vertex_and_zeros_match_an_independent_fit():
    """fit_parabola against numpy.polyfit (an independent least-squares route): coefficients,
    covariance scaled by RSS / (n - 3) without sigma, (X^T W X)^-1 with sigma; the vertex and
    the no-slip zeros of an off-centre parabola v = 2 - (y - 0.3)^2 (zeros 0.3 -+ sqrt 2);
    a parabola without real zeros has NaN zeros and width."""
    rng = np.random.default_rng(7)
    y = np.linspace(-1.2, 1.8, 15)
    v = 2.0 - (y - 0.3) ** 2 + rng.normal(0.0, 0.01, y.size)
    fit = analysis.fit_parabola(y, v)
    p, cov = np.polyfit(y, v, 2, cov=True)
    np.testing.assert_allclose(fit.coeffs, p[::-1], rtol=1e-10)
    np.testing.assert_allclose(fit.cov, cov[::-1, ::-1], rtol=1e-8)
    sig = rng.uniform(0.005, 0.02, y.size)
    fitw = analysis.fit_parabola(y, v, sigma=sig)
    pw, covw = np.polyfit(y, v, 2, w=1.0 / sig, cov="unscaled")
    np.testing.assert_allclose(fitw.coeffs, pw[::-1], rtol=1e-10)
    np.testing.assert_allclose(fitw.cov, covw[::-1, ::-1], rtol=1e-8)
    exact = analysis.fit_parabola(y, 2.0 - (y - 0.3) ** 2)
    assert exact.zeros == pytest.approx((0.3 - np.sqrt(2.0), 0.3 + np.sqrt(2.0)), rel=1e-12)
    assert exact.y_vertex == pytest.approx(0.3, rel=1e-12) and exact.v_max == pytest.approx(2.0, rel=1e-12)
    assert exact.width == pytest.approx(2 * np.sqrt(2.0), rel=1e-12)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")                        # no sqrt of a negative discriminant
        bowl = analysis.fit_parabola(y, 1.0 + y * y)         # c2 > 0, no real zeros
    assert all(np.isnan(bowl.zeros)) and np.isnan(bowl.width) and bowl.v_max == pytest.approx(1.0)
    with pytest.raises(ValueError, match="^y must contain at least 3 distinct values"):
        analysis.fit_parabola([0.0, 0.0, 1.0, 1.0], [1.0, 1.0, 2.0, 2.0])
    assert analysis.fit_parabola([0.0, 1.0, 2.0], [0.0, 1.0, 0.0]).v_max == pytest.approx(1.0)   # 3 points fit
    four = analysis.fit_parabola([0.0, 1.0, 2.0, 3.0], [0.0, 1.1, 0.9, -2.0])    # dof = 1: a scaled covariance
    assert np.all(np.isfinite(four.cov)) and four.cov[2, 2] > 0
    with pytest.raises(ValueError, match="^y must be a 1-D array with at least 3 points"):
        analysis.fit_parabola([0.0, 1.0], [1.0, 2.0])
    assert np.isnan(analysis.fit_parabola(y, np.zeros_like(y)).deviation)     # a fluid at rest: no scale


@pytest.mark.parametrize("weighted,n_true", [(False, 0.7), (True, 0.7), (False, 2.0)])
def test_fit_power_law_errors_and_intervals_match_an_independent_fit(weighted, n_true):
    """fit_power_law against numpy.polyfit in log space (an independent route to C, A and their
    covariance) and a finite-difference delta method for M: n = 1/A, n_err = se_A / A^2,
    n_ci = (1/(A + q se_A), 1/(A - q se_A)), M_ci = M exp(-+q se_lnM) with q Student's t at
    N - 2 dof (OLS) or the normal quantile (errors given); dof = N - 2."""
    from scipy import stats
    from refsim import theory
    rng = np.random.default_rng(11)
    w, M_true = 2.0, 0.4
    f_p = np.geomspace(0.5, 4.0, 6)
    v = theory.v_average(f_p, w, M_true, n_true) * np.exp(rng.normal(0.0, 0.03, f_p.size))
    v_err = 0.03 * v if weighted else None
    fit = analysis.fit_power_law(f_p, v, w, v_err=v_err, confidence=0.9)
    x, yv = np.log(f_p), np.log(v)
    if weighted:
        (A, C), cov = np.polyfit(x, yv, 1, w=1.0 / 0.03 * np.ones_like(x), cov="unscaled")
        q = stats.norm.ppf(0.95)
    else:
        (A, C), cov = np.polyfit(x, yv, 1, cov=True)
        q = stats.t.ppf(0.95, f_p.size - 2)
    cov_CA = cov[::-1, ::-1]
    assert (fit.A, fit.C) == pytest.approx((A, C), rel=1e-10)
    np.testing.assert_allclose(fit.cov, cov_CA, rtol=1e-8)
    assert fit.dof == f_p.size - 2 and fit.confidence == 0.9
    se_A = np.sqrt(cov_CA[1, 1])
    assert fit.n == pytest.approx(1 / A, rel=1e-10)
    assert fit.n_err == pytest.approx(se_A / A ** 2, rel=1e-8)
    assert fit.n_ci == pytest.approx((1 / (A + q * se_A), 1 / (A - q * se_A)), rel=1e-8)

    def lnM(C_, A_):
        return float(np.log(theory.consistency_from_fit(A_, C_, w)[1]))
    h = 1e-6
    jac = np.array([(lnM(C + h, A) - lnM(C - h, A)) / (2 * h), (lnM(C, A + h) - lnM(C, A - h)) / (2 * h)])
    se_lnM = np.sqrt(jac @ cov_CA @ jac)
    M = np.exp(lnM(C, A))
    assert fit.M == pytest.approx(M, rel=1e-10)
    assert fit.M_err == pytest.approx(M * se_lnM, rel=1e-6)
    assert fit.M_ci == pytest.approx((M * np.exp(-q * se_lnM), M * np.exp(q * se_lnM)), rel=1e-6)


def test_fit_power_law_open_interval_and_bounds():
    """When the interval of A reaches 0 the upper end of n's interval is inf; w > 0,
    0 < confidence < 1 and two distinct forces are required, two points suffice with errors."""
    f_p = np.array([1.0, 2.0, 4.0])
    v = np.array([1.0, 1.5, 1.6])                # A = 0.34 with a large scatter: A - q se_A < 0
    fit = analysis.fit_power_law(f_p, v, 1.0)
    assert fit.n_ci[1] == np.inf and np.isfinite(fit.n_ci[0])
    assert analysis.fit_power_law([1.0, 2.0], [1.0, 2.0], 1.0, v_err=[0.1, 0.1]).n == pytest.approx(1.0)
    for kw in (dict(w=0.0), dict(confidence=0.0), dict(confidence=1.0)):
        with pytest.raises(ValueError):
            analysis.fit_power_law(f_p, v, **(dict(w=1.0) | kw))
    with pytest.raises(ValueError, match="2 distinct"):
        analysis.fit_power_law([1.0, 1.0, 1.0], [1.0, 1.1, 1.2], 1.0)
    assert analysis.fit_power_law([1.0, 1.0, 2.0], [1.0, 1.1, 2.0], 1.0).n > 0     # 2 distinct of 3 suffice


def test_mean_std_over_seeds_per_layer_and_single_run():
    """Runs along axis 0: per-layer means and sample std (ddof = 1) for profiles; one run gives
    NaN std of the right shape; integers are accepted; n counts runs."""
    import warnings
    v = np.array([[1, 2, 3, 4], [3, 2, 1, 0], [2, 5, 2, 8]])
    s = analysis.mean_std_over_seeds(v)
    np.testing.assert_allclose(s.mean, [2, 3, 2, 4])
    np.testing.assert_allclose(s.std, [1, np.sqrt(3), 1, 4])
    assert s.n == 3
    with warnings.catch_warnings():
        warnings.simplefilter("error")                 # NaN by rule, not by a ddof = 1 warning
        one = analysis.mean_std_over_seeds(v[:1])
    assert one.n == 1 and one.std.shape == (4,) and np.all(np.isnan(one.std))
    s1 = analysis.mean_std_over_seeds([1, 2, 3])
    assert (s1.mean, s1.std, s1.n) == (2.0, 1.0, 3) and type(s1.mean) is float
    assert np.isnan(analysis.mean_std_over_seeds([5.0]).std)
    with pytest.raises(ValueError):
        analysis.mean_std_over_seeds(np.empty((0, 3)))


def test_steady_mean_is_mser5_then_blocking_with_its_arguments():
    """steady_mean(x) = block_average(x[detect_steady(x)]) with MSER-5 (batch 5) and the given
    max_fraction: a transient over 70 % of the series is cut at the 50 % limit by default and
    past it with max_fraction = 0.9."""
    rng = np.random.default_rng(3)
    t = np.arange(1000)
    x = np.where(t < 700, 1.0 - t / 700, 0.0) + rng.normal(0.0, 0.01, t.size)
    est, start = analysis.steady_mean(x)
    assert start == analysis.detect_steady(x, 5, 0.5) and start <= 500 and start % 5 == 0
    assert est == analysis.block_average(x[start:])
    est9, start9 = analysis.steady_mean(x, max_fraction=0.9)
    assert start9 == analysis.detect_steady(x, 5, 0.9) and start9 >= 650
    assert est9.mean == pytest.approx(0.0, abs=0.01)
    _, s7 = analysis.steady_mean(x, batch=7, max_fraction=0.9)
    assert s7 % 7 == 0 and s7 == analysis.detect_steady(x, 7, 0.9)


def test_newtonian_defaults_of_the_closed_forms():
    """n defaults to 1 (Newtonian): v_av = f_p w^2 / (12 mu), v_max = f_p w^2 / (8 mu) (10), (9)."""
    from refsim import theory
    assert float(theory.v_average(2.0, 3.0, 0.5)) == pytest.approx(2.0 * 9.0 / (12 * 0.5), rel=1e-14)
    assert float(theory.v_max(2.0, 3.0, 0.5)) == pytest.approx(2.0 * 9.0 / (8 * 0.5), rel=1e-14)
    assert float(theory.poiseuille_profile(0.75, 3.0, 2.0, 0.5)) == pytest.approx(
        2.0 * 9.0 / (8 * 0.5) * (1 - 0.25), rel=1e-14)


_NAN5 = [1.0, np.nan, 2.0, 3.0, 4.0]
_ANALYSIS_BAD = [
    ("block_average", dict(x=_NAN5), "x", "finite"),
    ("integrated_autocorrelation_time", dict(x=_NAN5), "x", "finite"),
    ("detect_steady", dict(x=_NAN5), "x", "finite"),
    ("steady_mean", dict(x=_NAN5), "x", "finite"),
    ("fit_parabola", dict(y=_NAN5, v=[1.0] * 5), "y", "finite"),
    ("fit_parabola", dict(y=[0.0, 1, 2, 3, 4], v=_NAN5), "v", "finite"),
    ("fit_parabola", dict(y=[0.0, 1, 2, 3, 4], v=[1.0] * 5, sigma=[1, 1, -1, 1, 1]), "sigma", "> 0"),
    ("deviation_from_parabola_same_max", dict(y=_NAN5, v=[1.0] * 5, w=1.0), "y", "finite"),
    ("deviation_from_parabola_same_max", dict(y=[0.0, 0.1, 0.2, 0.3, 0.4], v=_NAN5, w=1.0), "v", "finite"),
    ("fit_power_law", dict(f_p=_NAN5, v_av=[1.0] * 5, w=1.0), "f_p", "finite"),
    ("fit_power_law", dict(f_p=[1.0, -2, 3, 4, 5], v_av=[1.0] * 5, w=1.0), "f_p", "> 0"),
    ("fit_power_law", dict(f_p=[1.0, 2, 3, 4, 5], v_av=_NAN5, w=1.0), "v_av", "finite"),
    ("fit_power_law", dict(f_p=[1.0, 2, 3, 4, 5], v_av=[1.0, -2, 3, 4, 5], w=1.0), "v_av", "> 0"),
    ("fit_power_law", dict(f_p=[1.0, 2, 3, 4, 5], v_av=[1.0, 2, 3, 4, 5], w=1.0, v_err=[1, 1, 0, 1, 1]),
     "v_err", "> 0"),
    ("fit_resolution", dict(r_over_a=_NAN5, mu=[1.0] * 5, mu_err=[0.1] * 5), "r_over_a", "finite"),
    ("fit_resolution", dict(r_over_a=[1.0, 2, 3, 4, 5], mu=_NAN5, mu_err=[0.1] * 5), "mu", "finite"),
    ("fit_resolution", dict(r_over_a=[1.0, 2, 3, 4, 5], mu=[1.0] * 5, mu_err=_NAN5), "mu_err", "finite"),
    ("fit_resolution", dict(r_over_a=[1.0, -2, 3, 4, 5], mu=[1.0] * 5, mu_err=[0.1] * 5), "r_over_a", "> 0"),
    ("fit_resolution", dict(r_over_a=[1.0, 2, 3, 4, 5], mu=[1.0] * 5, mu_err=[0.1, 0, 0.1, 0.1, 0.1]),
     "mu_err", "> 0"),
]


@pytest.mark.parametrize("func,kw,name,rule", _ANALYSIS_BAD,
                         ids=[f"{f}-{n}-{'nan' if r == 'finite' else 'sign'}" for f, _, n, r in _ANALYSIS_BAD])
def test_analysis_errors_name_the_offending_argument(func, kw, name, rule):
    """Bad input to refsim.analysis raises a ValueError that starts with the argument's name."""
    with pytest.raises(ValueError, match=rf"^{re.escape(name)} must (be {re.escape(rule)}|be finite|have)"):
        getattr(analysis, func)(**kw)


def _mser_direct(x, batch=5, max_fraction=0.5):
    """MSER-5 straight from the docstring of :func:`refsim.analysis.detect_steady`."""
    x = np.asarray(x, float)
    k = x.size // batch
    if k < 4:
        return 0
    z = x[: k * batch].reshape(k, batch).mean(axis=1)
    d_max = min(int(max_fraction * k), k - 2)
    mser = [np.sum((z[d:] - z[d:].mean()) ** 2) / (k - d) ** 2 for d in range(d_max + 1)]
    return int(np.argmin(mser)) * batch


@pytest.mark.parametrize("n,batch,max_fraction", [(1000, 5, 0.5), (1000, 5, 0.9), (1000, 1, 1.0), (640, 8, 0.3),
                                                  (20, 5, 0.5), (23, 5, 1.0), (19, 5, 1.0)])
def test_detect_steady_is_the_documented_mser_minimiser(n, batch, max_fraction):
    """detect_steady returns the argmin over d <= min(max_fraction k, k - 2) of
    sum_{j>d} (Z_j - mean)^2 / (k - d)^2 (times the batch size), computed here by direct sums, on
    a decaying transient with noise; for a 2-D input the latest row start.  Defaults: batch 5,
    max_fraction 0.5."""
    rng = np.random.default_rng(n + batch)
    t = np.arange(n)
    x = 2.0 * np.exp(-t / (0.25 * n)) + rng.normal(0.0, 0.05, n)
    kw = {} if (batch, max_fraction) == (5, 0.5) else dict(batch=batch, max_fraction=max_fraction)
    assert analysis.detect_steady(x, **kw) == _mser_direct(x, batch, max_fraction)
    flat = rng.normal(0.0, 0.05, n)
    both = np.vstack([flat, x])
    assert analysis.detect_steady(both, **kw) == max(_mser_direct(flat, batch, max_fraction),
                                                     _mser_direct(x, batch, max_fraction))


def test_detect_steady_argument_bounds():
    """batch is an integer >= 1 and 0 < max_fraction <= 1; both ends that are allowed pass."""
    x = np.random.default_rng(0).normal(size=100)
    analysis.detect_steady(x, batch=1, max_fraction=1.0)
    for kw in (dict(batch=0), dict(batch=1.5), dict(max_fraction=0.0), dict(max_fraction=1.5)):
        with pytest.raises(ValueError, match=f"^{next(iter(kw))} must"):
            analysis.detect_steady(x, **kw)


def test_fit_resolution_with_two_resolutions_is_the_exact_line():
    """Two distinct R/a are enough (the documented minimum): the line through them,
    mu = mu_inf + b a/R, with the normal quantile for the interval."""
    fit = analysis.fit_resolution([2.0, 4.0], [2.0, 1.5], [0.1, 0.1])
    assert fit.mu_inf == pytest.approx(1.0, rel=1e-12)
    with pytest.raises(ValueError, match="2 distinct"):
        analysis.fit_resolution([2.0, 2.0, 2.0], [2.0, 1.5, 1.7], [0.1, 0.1, 0.1])
