"""What ``sph`` brings to the core's verbs (:class:`refsim.presets.MethodPresets`): its parts of the
presets of ``refsim reproduce`` (rank 1, after PD), the power-law carrier study (8) (SPH prescribes the
viscosity), its cases of ``refsim bench --work-precision`` with the c = 0 accuracy study against the
prescribed viscosity, and the warm-up of its compiled twins (:mod:`refsim_sph.compiled`)."""
from __future__ import annotations

from refsim.presets import BenchCases, MethodPresets, PresetPart


def power_law(scene) -> tuple[float, float]:
    """M of (8) and the default body force g0 of the power-law ``scene``
    (:meth:`refsim_sph.method.SPHMethod.parameters`)."""
    from .method import SPHMethod
    par = SPHMethod.parameters(scene)
    return par.consistency, par.g0


def viscosity(parameters) -> tuple[float, float]:
    """The prescribed dynamic viscosity ``nu rho0`` and the viscous relaxation time of a run's parameters."""
    return parameters.get("nu") * parameters.get("rho0", 1.0), parameters.get("viscous_time", "")


def warm_up() -> None:
    """Compile (or load from numba's cache) the compiled twins of :mod:`refsim_sph.compiled`; imported
    here, so that numba is imported only by a run of the compiled kernel."""
    from .compiled import warm_up as compile_pair_loops
    compile_pair_loops()


PRESETS = MethodPresets(
    method="sph",
    rank=1,
    reproduce={
        "quick": PresetPart(snapshot_steps=0),        # figure 3: SPH after equilibration
        # the power-law carrier (n = 0.5: a 2.5x smaller step, 60 s a run here) is in --full only: with it
        # the quick rheology figure would take 25 min instead of about 7 on the 2-core machine.  A
        # shear-thinning carrier's v_av grows as f_p^(1/n): at n = 0.5 the forces above g0 break the Mach
        # limit 0.3 of weakly compressible SPH, so its decade lies below g0
        "full": PresetPart(snapshot_steps=0, rheology_carriers=[
            {}, {"carrier": "power-law", "behavior_index": 0.5, "force_factors": [0.1, 0.316227766017, 1.0]}]),
        # R/a = R/w sqrt(N) = 2, 3, 4, 5, 7, 10 (the paper's N = 4e4 is R/a = 10); the paper's own
        # convergence check, R/a 10 -> 14 (N = 8e4) at c = 0.3: one seed, off the fit
        "resolution": PresetPart(resolution_particles=[1600, 3600, 6400, 10000, 19600, 40000],
                                 resolution_check={"particles": [80000], "concentrations": [0.0, 0.3], "seeds": 1}),
    },
    power_law=power_law,
    bench=BenchCases(
        stderr={"quick": [(0.15, 900, 4.5), (0.15, 1600, 4.5)], "full": [(0.15, 900, 6.0), (0.15, 2500, 4.5)]},
        # c = 0 to steady state: error of mu_eff (12) against the prescribed viscosity, profile against (9)
        c0_accuracy={"quick": [(900, None), (1600, None)],
                     "full": [(900, None), (2500, None), (900, 0.02), (2500, 0.02)]},
        viscosity=viscosity,
    ),
    warm_up=warm_up,
)
