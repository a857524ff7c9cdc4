"""The closed-form `analytic` method: Poiseuille flow (9)-(12) of a Newtonian suspension whose
viscosity follows Einstein's law (1) (2D, beta = 2) or the paper's fit (34).

It answers a channel scene through the same :class:`refsim.Result` as the particle methods,
in milliseconds: the profile is (9) with n = 1, ``v_av`` is (10), ``mu_eff`` is (12) and
equals ``mu_s(c)`` exactly.  The fluid is that of the installed method named by
:attr:`AnalyticMethod.fluid_of` (default :data:`FLUID_OF`, the SPH fluid of (30), (32): rho_f = 1,
nu = 0.4225, g = 2e-4, w = sqrt(N) a0 with a0 scaled to N by (21)), asked for through the registry,
so its numbers are directly comparable with that method's runs.
"""
from __future__ import annotations

import time

import numpy as np

import refsim.theory as theory
from refsim.interfaces import Method
from refsim.registry import get_method
from refsim.result import Result
from refsim.scene import SceneError
from refsim.version import __version__

#: the method whose fluid the closed form describes (its ``parameters(scene)``: a0 ``a``, body force
#: ``g0``, density ``rho_nominal``, viscosity ``mu0`` and ``nu``): the SPH fluid of (30), (32)
FLUID_OF = "sph"


def relative_viscosity(c, model: str = "fit34"):
    """mu_s(c) / mu_s(0) by Einstein (1) in 2D or the fit (34) (:func:`refsim.theory.relative_viscosity`)."""
    try:
        return theory.relative_viscosity(c, model)
    except ValueError:
        raise SceneError("viscosity_model", model, "one of fit34, einstein") from None


class AnalyticMethod(Method):
    """Closed-form Poiseuille profile of a Newtonian suspension (section 2)."""

    name = "analytic"
    description = "closed-form Poiseuille flow (9)-(12), viscosity by Einstein (1) or fit (34)"
    carriers = ("newtonian", "power-law")
    label, color = "analytic", "tab:green"
    #: name of the installed method whose fluid this closed form is (:data:`FLUID_OF` by default)
    fluid_of: str = FLUID_OF

    def __init__(self, fluid_of: str | None = None):
        if fluid_of is not None:
            self.fluid_of = fluid_of

    def fluid_parameters(self, scene):
        """The parameters of the fluid for ``scene``: those of method :attr:`fluid_of`
        (``get_method(fluid_of).parameters(scene)``, scaled to N by (21)-(22))."""
        try:
            parameters = get_method(self.fluid_of).parameters
        except (SceneError, AttributeError):
            raise SceneError("method", self.name, f"an installed method {self.fluid_of!r} with parameters(scene) "
                             f"(the analytic method's fluid is that method's fluid)") from None
        return parameters(scene)

    def validate(self, scene) -> None:
        if scene.proppant is not None:   # the closed form knows c, not where disks are: never ignore them
            raise SceneError("proppant", scene.proppant, "no explicit disks with the analytic method (a closed "
                             "form of the concentration: give concentration instead, or a particle method)")
        if scene.carrier == "power-law" and (scene.concentration > 0 or scene.proppant):
            raise SceneError("carrier", scene.carrier, "newtonian when c > 0 (no closed form for a suspension "
                             "in a power-law carrier; the power-law carrier alone, c = 0, has (9)-(10))")

    def build(self, scene, rng):
        raise NotImplementedError("the analytic method answers in closed form; call run()")

    def run(self, scene, *, progress=None, out=None, checkpoint_every=None):
        t0 = time.perf_counter()
        n_side = int(round(np.sqrt(scene.n_particles)))
        par = self.fluid_parameters(scene)                               # (30), (32) scaled by (21)-(22)
        a0, g0, rho_f = par.a, par.g0, par.rho_nominal
        w = n_side * a0
        f_p = rho_f * g0                      # rho_s g is held fixed at every c (section 4)
        mu0 = par.mu0
        self.validate(scene)
        n = float(scene.behavior_index) if scene.carrier == "power-law" else 1.0
        if scene.carrier == "power-law":
            mu = float(scene.consistency if scene.consistency is not None
                       else theory.wall_matched_consistency(mu0, f_p, w, n))
        else:
            mu = mu0 * float(relative_viscosity(scene.concentration, scene.viscosity_model))
        edges = np.linspace(0.0, w, scene.n_layers + 1)
        y = 0.5 * (edges[1:] + edges[:-1])
        # layer averages of (9) (exact), as a particle method's layers would give:
        # the antiderivative of 1 - |eta|^k, k = (n + 1)/n, is eta - sign(eta) |eta|^(k + 1) / (k + 1)
        vm = float(theory.v_max(f_p, w, mu, n))
        k = (n + 1.0) / n
        eta_lo, eta_hi = 2 * edges[:-1] / w - 1, 2 * edges[1:] / w - 1
        F = lambda e: e - np.sign(e) * np.abs(e) ** (k + 1) / (k + 1)  # noqa: E731
        v = vm * (F(eta_hi) - F(eta_lo)) / (eta_hi - eta_lo)
        v_av = float(theory.v_average(f_p, w, mu, n))
        rho_s = rho_f * (1 + (scene.density_ratio - 1) * scene.concentration)
        res = Result(
            method=self.name, concentration=float(scene.concentration), n_particles=int(scene.n_particles),
            seed=int(scene.seed), steps=0, dt=0.0, time=0.0, channel_width=float(w),
            channel_width_definition="w = round(sqrt(N)) a0, the no-slip planes of the analytic profile",
            body_force=float(f_p / rho_s), density=float(rho_s), f_p=float(f_p), v_av=v_av, v_av_stderr=0.0,
            mu_eff=float(theory.effective_viscosity(f_p, w, v_av)), mu_eff_stderr=0.0,
            parabola_deviation=0.0, profile={"y": y.tolist(), "v": v.tolist(), "v_stderr": [0.0] * len(y)},
            wall_seconds=time.perf_counter() - t0, particle_steps_per_second=0.0,
            refsim_version=__version__, hydrodynamic_width=float(w), v_max=vm,
            concentration_requested=float(scene.concentration), stopped_because="closed form",
            scene=scene.to_dict(),
            parameters={"nu": par.nu, "rho_f": rho_f, "mu0": mu0, "mu_s": mu, "g0": g0, "a0": a0,
                        "viscosity_model": scene.viscosity_model, "carrier": scene.carrier,
                        "behavior_index": n, "consistency": mu},
        )
        if out is not None:
            res.save(out)
        return res
