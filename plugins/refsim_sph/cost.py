"""The cost model of ``sph`` for ``refsim run --rtol`` (:class:`refsim.plan.CostModel`).

``measured``: the end of each seed-1 standard-error curve of ``refsim bench --work-precision --out
docs/images`` (docs/images/work_precision.csv, docs/work-precision.md; a test checks the two agree);
at c = 0 the run to steady state of the accuracy study (the laminar SPH fluid has no noise to speak
of: its run stops at the first check after min_time, and the error is the bias).  Beyond the
measured N: the viscosity is a parameter, so tau is fixed; with disks the noise is their arrangement
(the same number at every N), A fixed; the step goes as t* (26) (the sound limit binds up to N ~ 2.2e4).

The step and the wait are the method's own (``SPHMethod.time_step``, ``SPHMethod.run_times``): they
are asked of the registered method :data:`METHOD`, so this module, which the method imports for its
``cost_model``, does not import the method.
"""
from refsim.plan import MEASURED_FROM, CostModel
from refsim.registry import get_method, make_scene

#: the method this is the cost model of (``SPHMethod.name``)
METHOD = "sph"
#: the start's local step limit over the viscous one with disks (method.LOCAL_TARGET), measured at
#: N = 4e4, c = 0.3: 0.0307 against 0.0333
LOCAL_OVER_VISCOUS = 0.92


def time_step(n_particles: int, concentration: float) -> float:
    """The default step at N: the smallest of the stability limits (params.dt_limits); with disks,
    where the viscous limit binds, the start's local limit below it (LOCAL_OVER_VISCOUS)."""
    scene = make_scene(method=METHOD, n_particles=int(n_particles), concentration=float(concentration),
                       until_steady=True)
    dt, lim = get_method(METHOD).time_step(scene)
    if concentration > 0 and min(lim, key=lim.get) == "viscous":
        dt *= LOCAL_OVER_VISCOUS
    return dt


def start_scale(scene) -> float:
    """The wait before averaging (``SPHMethod.run_times``: tau_s ln(A0 / (rtol / 4))) for the scene's
    start over the wait from the paper's start (the measured runs'): 0.58 from a measured
    ``start_mu_rel`` at c = 0.3 (A0 = 0.15 instead of (34) - 1 = 1.37), 0.94 from rest (A0 = 1);
    1 at c = 0."""
    if not (scene.concentration > 0 or scene.proppant):
        return 1.0
    method = get_method(METHOD)
    paper = scene.replace(init="poiseuille", start_mu_rel=None)
    return method.run_times(scene, 1.0, True)[0] / method.run_times(paper, 1.0, True)[0]


COST_MODEL = CostModel(
    measured={0.0: {900: {'B': 2e-05,
                          'bias': -0.00102707,
                          'build': 0.0,
                          'dt': 0.375588,
                          'min_time': 319.25,
                          'n_total': 1020,
                          'rate': 762300.0,
                          's': 0.0,
                          'steady_start': 259.156,
                          'tau': 863.253},
                    2500: {'B': 1e-05,
                           'bias': -0.000264398,
                           'build': 0.0,
                           'dt': 0.225353,
                           'min_time': 251.494,
                           'n_total': 2700,
                           'rate': 1344700.0,
                           's': 0.0,
                           'steady_start': 224.902,
                           'tau': 863.253}},
              0.15: {900: {'B': 0.15828,
                           'build': 0.01,
                           'dt': 0.375588,
                           'min_time': 2634.24,
                           'n_total': 964,
                           'rate': 1037600.0,
                           's': 0.00685,
                           'steady_start': 3310.44,
                           'tau': 664.833},
                     2500: {'B': 0.12927,
                            'build': 0.01,
                            'dt': 0.225353,
                            'min_time': 2634.24,
                            'n_total': 2591,
                            'rate': 1365200.0,
                            's': 0.00677,
                            'steady_start': 3292.41,
                            'tau': 664.833}}},
    a_exponent=(0.0, 0.0), tau_exponent=0.0, dt_exponent=-0.5, slow_mode_at_c0=False, source=MEASURED_FROM,
    time_step=time_step, start_scale=start_scale)
