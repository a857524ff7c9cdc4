"""The SPH parameters (30), (32) at N0 = 4e4 and their scaling to N (section 3.3), and the
time-step limits.

At N0 = 4e4: ``m = 0.09``, ``a = a0 = 0.3`` (so the nominal density ``m / a0^2 = 1``),
``f = 0.3``, smoothing length ``a_cut = 2.5 a``, sound speed ``v_s = sqrt(6 f a / m) = 2.449``,
``B = rho0 v_s^2 / 7`` (so ``K = gamma B = rho0 v_s^2``), ``gamma = 7``, ``eps = 1e-3``,
kinematic viscosity ``nu = 0.23 a_cut v_s = 0.4225`` (see :mod:`refsim_sph.force` for that
reading of (32)), body force ``g = 6e-5 f / m = 2.0e-4``, ``t* = 2 pi sqrt(m a / (6 f))`` (26)
and the paper's step ``dt = 0.02 t*``.

Across N the spacing, smoothing length and mass scale by (21), (22)
(:func:`refsim.theory.scale_sph`) and the force constants of (14), (20) like PD's f by (22);
``nu`` and ``g`` are model inputs and stay fixed (end of section 3.3).  So the box side
``w = sqrt(N) a0 = 60``, the density, the sound speed, the viscosity, the Reynolds number
(27) (~30) and the viscous time ``w^2 / (pi^2 nu) ~ 863`` are the same at every N, while
t* and the step shrink as ``sqrt(N0 / N)``.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

import refsim.theory as theory

N0 = 4.0e4
A0, M0, F0 = 0.3, 0.09, 0.3
H_OVER_A = 2.5            # a_cut / a (32)
GAMMA = 7.0
EPS = 1.0e-3
BETA = 0.23               # beta / (a_cut v_s) of (32), read as nu / (a_cut v_s)
MG_OVER_F = 6.0e-5        # (32)
DT_OVER_TSTAR = 0.02      # (32)
#: cut-off / a of (14) for proppant-fluid and proppant-wall: 1 = truncated at r = a, purely
#: repulsive like proppant-proppant.  With PD's 2.1 a the attractive well glues SPH fluid (which
#: has no thermal motion to break the bond) to the disks and the disks to each other: measured
#: mu_rel(0.15) = 3.1 with a plug-like profile at N = 2500, against 1.7 truncated at a.
SPLINE_CUTOFF = 1.0
P_TARGET = 0.01           # equilibration target pressure / K (section 4)
#: mean fluid pressure / K during the run.  The equilibration ends at 0.01 K (section 4); the run
#: then starts from the same configuration with rho0 re-solved for this mean pressure.  A
#: background pressure p_b adds the force p_b sum_j (1/rho_i^2 + 1/rho_j^2) m^2 grad psi_ij, zero
#: on a regular neighbourhood only: between lattice rows sliding past each other it is a
#: registry-dependent friction.  Measured at c = 0, N = 900 (start-up from rest, RMS error of
#: the profile over one viscous time): 0.1 % at p_b = 0, 0.2 % at 0.001 K, 1.6 % at 0.01 K,
#: 7 % at 0.03 K; at N = 2500 from the exact profile the steady mu_eff is off by 0.04 % at
#: p_b = 0 and 0.4 % (1.8 % on the centre line) at 0.01 K.
P_RUN = 0.0

# time-step limits (Monaghan 1992; Morris, Fox & Zhu 1997) with h_eff = a_cut / 2: the Lucy
# kernel of support a_cut has the width (RMS radius 0.4226 a_cut) of the cubic spline of
# smoothing length 0.531 a_cut, the h those limits are stated for.
#: Sound CFL number: Monaghan's 0.4.  Measured at N = 1600: with proppant (c = 0.25-0.3, 5 seeds,
#: 3000 time units) runs are stable at 0.5 (and were at 2 x 0.25, diverging at 3 x 0.25); at c = 0
#: mu_eff is off by -0.0835 % at 0.25, 0.375 and 0.5 alike (the step is not what limits accuracy),
#: while the cost falls as 1/CFL.
CFL_SOUND = 0.4
#: Viscous number: 0.1 (Morris et al. give 0.125).  With h_eff = a_cut / 2 the linearised viscous
#: damping of a bulk fluid particle is gamma dt = 1.09 (median; 1.8 at the worst) at 0.125, against
#: the leap-frog bound gamma dt < 2 that contacts beside it tighten (2 gamma dt + omega^2 dt^2 < 4,
#: see Simulation.stability); at 0.1 the bulk keeps 2 gamma dt <= 2.9 and only fluid in a gap
#: between disks needs the sub-steps (measured at N = 4e4, c = 0.3).
CFL_VISCOUS = 0.1
CFL_FORCE = 0.25
CONTACT = 0.1             # dt <= 0.1 t*: the spline contacts (14) of proppant (omega t* = 2 pi)


def _scale(n_particles):
    s = theory.scale_sph(A0, M0, N0, n_particles)
    return float(s["a"]), float(s["m"])


@dataclass(frozen=True)
class SPHParameters:
    """Every physical parameter of the SPH model at one N (:func:`sph_parameters`), in the form of
    :class:`refsim_pd.params.PDParameters`: a frozen dataclass, reported through :meth:`as_dict`.

    a, a0 : lattice spacing (30) scaled by (21); m, f : mass and force constant (30), (22);
    a_cut, h_eff : kernel support 2.5 a (32) and the effective smoothing length a_cut / 2;
    v_s, rho_nominal, B, K, gamma : sound speed sqrt(6 f a / m), m / a^2, the Monaghan equation of
    state's B = rho v_s^2 / gamma and K = gamma B (19); eps, eps_a2 : the viscous term's epsilon (19)
    and eps a^2; nu, mu0 : kinematic and dynamic viscosity (32); g0 : body force; t_star : (26);
    a_core, f_core : the core potential (20); spline_cutoff : range of the proppant contacts (14);
    p_target, p_run : mean pressure of the equilibration and of the run's start; dt_paper : 0.02 t*.
    The power-law carrier (8) adds behavior_index n, consistency M and its regularisation
    (:func:`power_law_parameters`); they are None for a Newtonian carrier.
    """

    a: float
    a0: float
    m: float
    f: float
    a_cut: float
    h_eff: float
    v_s: float
    rho_nominal: float
    B: float
    K: float
    gamma: float
    eps: float
    eps_a2: float
    nu: float
    mu0: float
    g0: float
    t_star: float
    a_core: float
    f_core: float
    spline_cutoff: float
    p_target: float
    p_run: float
    dt_paper: float
    behavior_index: float | None = None
    consistency: float | None = None
    wall_shear_rate: float | None = None
    shear_floor: float | None = None
    shear_cap: float | None = None
    mu_max: float | None = None
    mu_wall: float | None = None
    nu_max: float | None = None

    @property
    def power_law(self) -> bool:
        """True for a power-law carrier (8)."""
        return self.behavior_index is not None

    def as_dict(self) -> dict:
        """The parameters as ``result.json`` reports them (the power-law ones only for that carrier)."""
        return {k: v for k, v in asdict(self).items() if v is not None}


def sph_parameters(n_particles: int, body_force: float | None = None) -> SPHParameters:
    """All physical parameters of the SPH model at ``n_particles`` lattice sites.

    Returns an :class:`SPHParameters` (reported as ``result.parameters`` by its ``as_dict``).
    """
    a, m = _scale(n_particles)
    f = F0 * math.sqrt(N0 / n_particles)                # (22), as PD's f
    a_cut = H_OVER_A * a
    v_s = theory.sound_speed(f, a, m)                     # = 2.449 at every N
    rho_nom = m / a ** 2                                  # = 1
    B = rho_nom * v_s ** 2 / GAMMA
    nu = BETA * H_OVER_A * A0 * math.sqrt(6.0 * F0 * A0 / M0)   # fixed: 0.23 a_cut(N0) v_s
    t_star = theory.t_star(m, a, f)
    g0 = MG_OVER_F * F0 / M0 if body_force is None else float(body_force)
    return SPHParameters(a=a, a0=a, m=m, f=f, a_cut=a_cut, h_eff=0.5 * a_cut, v_s=v_s, rho_nominal=rho_nom,
                         B=B, K=GAMMA * B, gamma=GAMMA, eps=EPS, eps_a2=EPS * a * a, nu=nu, mu0=nu * rho_nom,
                         g0=g0, t_star=t_star, a_core=a, f_core=f, spline_cutoff=SPLINE_CUTOFF * a,
                         p_target=P_TARGET * GAMMA * B, p_run=P_RUN * GAMMA * B, dt_paper=DT_OVER_TSTAR * t_star)


#: power-law carrier: the shear rate is regularised as ``sqrt(gamma_dot^2 + gamma_0^2)`` with
#: ``gamma_0 = SHEAR_FLOOR * gamma_w`` (gamma_w the wall shear rate of (9)).  On the centre line of a
#: Poiseuille flow gamma_dot -> 0 and the viscosity M gamma_dot^(n - 1) of n < 1 would be infinite; the
#: floor changes the stress only where |y| < y_0 = (w/2) (gamma_0 / gamma_w)^n, where the velocity can
#: then differ from (9) by at most gamma_0 y_0 = (n + 1)/n 0.01^(1 + n) v_m: 0.3 % of v_m at n = 0.5.
SHEAR_FLOOR = 0.01
#: shear-thickening carrier (n > 1): the viscosity is capped at its value at this multiple of the
#: wall shear rate (the highest rate of a channel flow without proppant is the wall's)
SHEAR_CAP = 3.0


def power_law_parameters(par: SPHParameters, w: float, n: float, M: float | None) -> dict:
    """Consistency, wall shear rate, regularisation and the largest viscosity of a power-law carrier.

    The wall stress of a channel flow is ``tau_w = f_p w / 2`` whatever the rheology (6); the default
    ``M = mu0 gamma_N^(1 - n)`` with ``gamma_N = tau_w / mu0`` (the Newtonian wall shear rate) gives
    the wall the Newtonian viscosity mu0, so Reynolds and Mach numbers stay those of the paper.
    ``mu_max`` (the largest local viscosity, which sets the viscous time-step limit) is
    ``M gamma_0^(n-1)`` for n < 1 and ``M (SHEAR_CAP gamma_w)^(n-1)`` for n > 1.
    """
    f_p = par.rho_nominal * par.g0
    tau_w = 0.5 * f_p * w
    if M is None:
        M = float(theory.wall_matched_consistency(par.mu0, f_p, w, n)) if f_p > 0 else par.mu0
    gamma_w = (tau_w / M) ** (1.0 / n) if tau_w > 0 else 0.0
    gamma_0 = SHEAR_FLOOR * gamma_w if gamma_w > 0 else 1e-12
    mu_max = M * (gamma_0 ** (n - 1.0) if n < 1 else (SHEAR_CAP * gamma_w) ** (n - 1.0) if n > 1 else 1.0)
    return dict(behavior_index=float(n), consistency=float(M), wall_shear_rate=float(gamma_w),
                shear_floor=float(gamma_0), shear_cap=float(SHEAR_CAP * gamma_w), mu_max=float(mu_max),
                mu_wall=float(M * gamma_w ** (n - 1.0)) if gamma_w > 0 else float(M),
                nu_max=float(mu_max / par.rho_nominal))


def dt_limits(par: SPHParameters, proppant: bool = True, v_max: float = 0.0) -> dict:
    """Stability limits of the explicit step (each a maximal dt).

    ``sound``: ``0.4 h_eff / (v_s + v_max)`` (CFL); ``viscous``: ``0.1 h_eff^2 / nu`` (``nu_max``, the
    largest local kinematic viscosity, for a power-law carrier);
    ``force``: ``0.25 sqrt(h_eff / g)`` for the body force; ``contact``: ``0.1 t*`` for the
    spline contacts (14) of proppant members (leap-frog is unstable at ``dt > t*/pi``).
    These hold for a regular neighbourhood; where contacts and viscosity add up beyond them
    (fluid squeezed between disks) the run sub-steps (:meth:`refsim.simulation.Simulation.stability`).
    """
    h = par.h_eff
    lim = {"sound": CFL_SOUND * h / (par.v_s + v_max),
           "viscous": CFL_VISCOUS * h * h / (par.nu_max if par.power_law else par.nu) if par.nu > 0 else math.inf,
           "force": CFL_FORCE * math.sqrt(h / par.g0) if par.g0 > 0 else math.inf}
    if proppant:
        lim["contact"] = CONTACT * par.t_star
    return lim


def viscous_time(par: SPHParameters, w: float) -> float:
    """Decay time of the slowest mode of the start-up flow, ``w^2 / (pi^2 nu)``.

    For a power-law carrier a perturbation diffuses with the tangent viscosity ``n mu(gamma_dot)``;
    with the wall-matched M (``mu = mu0`` at the wall) it is at least ``n mu0`` everywhere for n < 1,
    so ``w^2 / (pi^2 n nu)`` bounds the decay time (measured at N = 900: 1250 for n = 0.5 against the
    bound 1730).  For n > 1 the low-viscosity core is thin and the Newtonian time holds (measured:
    700 for n = 1.4 against 863)."""
    tau = w * w / (math.pi ** 2 * par.nu)
    n = par.behavior_index if par.power_law else 1.0
    return tau / n if n < 1 else tau


#: Verlet skin in units of the spacing a (pairs within a_cut + skin are kept).
SKIN = 0.3


def rho0_for_pressure(rho, B, gamma, p_target):
    """The ``rho0`` for which the mean of ``B ((rho_i/rho0)^gamma - 1)`` equals ``p_target``."""
    rho = np.asarray(rho, float)
    return float((np.mean(rho ** gamma) / (1.0 + p_target / B)) ** (1.0 / gamma))
