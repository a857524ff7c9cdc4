"""Parameters of the particle-dynamics fluid, eqs. (30)-(31), scaled to N by (21)-(28).

All numbers are in the paper's reduced units.  The reference system has
``N0 = 4e4`` lattice sites; a scene with N sites uses

    a = sqrt(N0/N) a_ref,  m = (N0/N) m_ref,  f = sqrt(N0/N) f_ref,  g = (N0/N) g_ref   (21), (22), (28)

so that the box side ``w = sqrt(N) a0``, the density ``m / a0^2``, the sound speed
``v_s = sqrt(6 f a / m)`` and the Reynolds number (27) stay fixed.  Every length
(a0, a_cut, stripe width, skin) is a fixed multiple of ``a``, every time (dt) of
``t* = 2 pi sqrt(m a / (6 f))`` (26), every energy (kT) of the well depth ``D = f a / 12``.
The scaling uses the lattice actually built, ``N = round(sqrt(N_scene))^2``, so the
box side is exactly ``200 a0_ref = 58.8`` for every N.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import refsim.theory as theory
from refsim.theory import scale_pd

#: Reference system of (30)-(31).
N0 = 40_000
M_REF, A_REF, F_REF = 0.09, 0.3, 0.3
MG_OVER_F = 2.58e-5                         # (31)
G_REF = MG_OVER_F * F_REF / M_REF           # 8.6e-5, body force per unit mass at N0
ACUT_OVER_A = 2.1                           # (31)
A0_OVER_A = 0.98                            # (31) lattice spacing
DT_OVER_TSTAR = 0.01                        # (31)
KT_OVER_D = 1.5                             # (31), D = f a / 12 the LJ well depth
V0_OVER_VS = 0.14                           # (31) magnitude of the initial random velocities
STRIPE_OVER_A = 5.0                         # thermostat stripe width (section 3.1)
SKIN_OVER_A = 0.5                           # Verlet skin (speed only): 0.3-0.6 a within 10 % at N = 2500, 10000 and 1600

#: Below this N the default body force is not scaled up further by (28): g0(N) = g0(N_NEWTONIAN).
#: (28) keeps Re fixed, but it makes the wall shear rate in units of t* grow as N0/N, and below
#: N ~ 2500 the PD fluid, and much more the suspension, shear-thins (the paper's premise is a
#: Newtonian fluid and only "laminar" flow, not an exact Re).  Measured at N = 1600 (R/a = 1.96,
#: 3-5 seeds, 1200-1500 time units): with the (28) force 2.15e-3, mu0 = 1.525 +- 0.019 and
#: mu_rel(0.15) = 1.16 +- 0.04, mu_rel(0.3) = 1.73 +- 0.13; with half of it, mu0 = 1.70 +- 0.06,
#: mu_rel(0.15) = 1.33 +- 0.11, mu_rel(0.3) = 2.12 +- 0.13 (power-law index (13) of the c = 0.3
#: suspension n ~ 0.66 at the (28) force).  At equal body force (25) holds (plugins/refsim_pd/tests/test_pd.py), so
#: the viscosity estimate mu_pd(N) of (25) is right at the capped force too.
N_NEWTONIAN = 2500

#: Largest accepted time step, in units of t*.  Measured on a periodic PD fluid without thermostat
#: (leap-frog, 50 t*): at the thermostat temperature kT = 1.5 D the energy error stays below
#: 2e-3 K up to 0.015 t*, jumps by ~10 % at 0.02 t* and explodes (NaN) at 0.025 t*; in a fluid
#: 1.5 times hotter (the channel runs 10-30 % above kT, more at small N) it explodes at 0.0175 t*.
#: The limit keeps a factor 2 to the blow-up at kT and 1.4 at 1.5 kT; the paper uses 0.01 t*.
DT_MAX_OVER_TSTAR = 0.0125

#: Default time step = DT_MAX_OVER_TSTAR t* times this safety factor (the issue of "time step from
#: the stability limits").  Measured at N = 1600, c = 0, 1400 time units, seeds 0-2: mu = 1.680 +- 0.060
#: (std) at the paper's 0.01 t* and 1.656 +- 0.056 at 0.0125 t* (difference -1.4 +- 2.8 %), for 25 %
#: fewer steps.  ``dt_factor = 0.01`` gives the paper's step.
DT_SAFETY = 1.0

#: Emergent shear viscosity of the PD fluid referred to N0 by (25): mu(N) = MU_REF sqrt(N0/N).
#: Measured at c = 0 in Poiseuille flow at N = 2500 with the paper's body force (28), eq. (12) with
#: the nominal width w = n a0: mu = 1.263, 1.289, 1.262 (seeds 1-3; 3000, 1500, 1500 time units),
#: mean 1.271 +- 0.009 (seed scatter), so MU_REF = 0.318 +- 0.003.
MU_REF = 0.318
MU_REF_ERR = 0.003
MU_REF_MEASURED_AT = 2500

#: Measured mu sqrt(N/N0) (nominal w; c = 0, seed 1, 2000-3000 time units; the errors are blocking
#: errors of one run, which underestimate the seed-to-seed scatter, 2-8 %, by a factor 2-4).
#: It is not constant at the paper's body force (28): the dimensionless shear rate (wall rate
#: times t*) grows as N0/N (0.34 at N = 900, 0.1 at 2500, 0.025 at 10000) and the fluid shear-thins
#: and heats.  At equal body force (equal shear rate) N = 900 and 1600 follow (25) within the
#: seed scatter (plugins/refsim_pd/tests/test_pd.py).
MU_MEASURED = {  # N: ((body force, mu sqrt(N/N0), error), ...)
    900: ((3.822e-3, 0.2496, 0.0013), (1.376e-3, 0.350, 0.003), (0.956e-3, 0.360, 0.006)),
    1600: ((2.150e-3, 0.2960, 0.0025), (1.376e-3, 0.330, 0.012), (1.344e-3, 0.3275, 0.0018)),
    2500: ((1.376e-3, 0.3178, 0.0022),),
    10000: ((0.344e-3, 0.3375, 0.0022),),
}


def lattice_n(n_particles: int) -> int:
    """Number of lattice sites actually built for a scene of ``n_particles``: round(sqrt N)^2."""
    return int(round(math.sqrt(n_particles))) ** 2


def mu_pd(n_particles: int) -> float:
    """Estimated PD fluid viscosity at N lattice sites, (25) applied to :data:`MU_REF`."""
    return MU_REF * math.sqrt(N0 / lattice_n(n_particles))


@dataclass(frozen=True)
class PDParameters:
    """The PD parameters of one resolution (every number ``result.json`` documents).

    Attributes
    ----------
    n : int
        Lattice sites N the scaling uses.
    a, m, f : float
        Equilibrium distance, particle mass and force constant of (14), scaled by (21)-(22).
    a0, a_cut, b : float
        Lattice spacing 0.98 a, cut-off 2.1 a and the spline's inner radius (13/7)^(1/6) a.
    t_star, dt : float
        Oscillation period (26) and the time step.
    v_s, D, kT, v0 : float
        Sound speed sqrt(6 f a / m), well depth f a / 12, thermostat temperature 1.5 D and
        initial random speed 0.14 v_s.
    g0 : float
        Fluid body force per unit mass, (28); the particles get ``g0 rho_f / rho_s`` (section 4).
    mu : float
        Estimated fluid viscosity at this N (:func:`mu_pd`).
    stripe, skin : float
        Thermostat stripe width 5 a and Verlet skin.
    """

    n: int
    a: float
    m: float
    f: float
    a0: float
    a_cut: float
    b: float
    t_star: float
    dt: float
    v_s: float
    D: float
    kT: float
    v0: float
    g0: float
    mu: float
    stripe: float
    skin: float

    def as_dict(self) -> dict:
        return asdict(self)


def default_body_force(n_particles: int) -> float:
    """Default fluid body force per unit mass: (28), ``G_REF N0 / N``, for N >= :data:`N_NEWTONIAN`,
    and its value at N_NEWTONIAN below (a Newtonian fluid rather than the paper's Re at small N)."""
    return G_REF * N0 / max(lattice_n(n_particles), N_NEWTONIAN)


def pd_parameters(n_particles: int, *, dt: float | None = None, dt_factor: float | None = None,
                  body_force: float | None = None) -> PDParameters:
    """PD parameters (30)-(31) scaled to ``n_particles`` by (21)-(28).

    Parameters
    ----------
    n_particles : int
        Scene N; the scaling uses the built lattice ``round(sqrt N)^2``.
    dt, dt_factor : float, optional
        Time step, or time step over t* (default the stability limit 0.0125; the paper's is 0.01).
    body_force : float, optional
        Fluid body force g0 per unit mass (default mg/f = 2.58e-5 at N0, scaled by (28) down to
        N = :data:`N_NEWTONIAN` and held there below it, 1.376e-3).
    """
    n = lattice_n(n_particles)
    s = scale_pd(A_REF, M_REF, F_REF, G_REF, N0, n)
    a, m, f = s["a"], s["m"], s["f"]
    t_star = theory.t_star(m, a, f)
    if dt is None:
        dt = (DT_SAFETY * DT_MAX_OVER_TSTAR if dt_factor is None else dt_factor) * t_star
    D = f * a / 12
    v_s = theory.sound_speed(f, a, m)
    return PDParameters(n=n, a=a, m=m, f=f, a0=A0_OVER_A * a, a_cut=ACUT_OVER_A * a,
                        b=(13 / 7) ** (1 / 6) * a, t_star=t_star, dt=float(dt), v_s=v_s, D=D,
                        kT=KT_OVER_D * D, v0=V0_OVER_VS * v_s,
                        g0=default_body_force(n) if body_force is None else float(body_force),
                        mu=mu_pd(n), stripe=STRIPE_OVER_A * a, skin=SKIN_OVER_A * a)
