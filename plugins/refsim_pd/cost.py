"""The cost model of ``pd`` for ``refsim run --rtol`` (:class:`refsim.plan.CostModel`).

``measured``: the end of each seed-1 standard-error curve of ``refsim bench --work-precision --out
docs/images`` (docs/images/work_precision.csv, docs/work-precision.md; a test checks the two agree).
Beyond the measured N: the noise of the fluid alone is the thermal noise of the centre of mass,
``std(v) ~ sqrt(kT / M)`` with ``kT ~ D = f a / 12 ~ 1/N`` and M fixed, so ``A = (std/mean) sqrt(2 tau)
~ N^-1/4``; with disks it is their arrangement (the same number of disks at every N), ``A ~ sqrt(tau)
~ N^1/4``; tau goes as ``N^1/2`` by the viscosity (25); the step is a fixed fraction of t* (26).
"""
from refsim.plan import MEASURED_FROM, CostModel

COST_MODEL = CostModel(
    measured={0.0: {900: {'B': 0.44603,
                          'build': 0.0,
                          'dt': 0.0641275,
                          'min_time': 516.165,
                          'n_total': 1020,
                          'rate': 2090900.0,
                          's': 0.05383,
                          'steady_start': 538.158,
                          'tau': 172.055},
                    2500: {'B': 0.14352,
                           'build': 0.0,
                           'dt': 0.0384765,
                           'min_time': 860.274,
                           'n_total': 2700,
                           'rate': 2268600.0,
                           's': 0.01614,
                           'steady_start': 1057.33,
                           'tau': 286.758},
                    10000: {'B': 0.14307,
                            'build': 0.0,
                            'dt': 0.0192382,
                            'min_time': 1720.55,
                            'n_total': 10400,
                            'rate': 2216900.0,
                            's': 0.01192,
                            'steady_start': 1720.59,
                            'tau': 573.516}},
              0.15: {1024: {'B': 0.40788,
                            'build': 0.07,
                            'dt': 0.0601195,
                            'min_time': 550.575,
                            'n_total': 1174,
                            'rate': 1671800.0,
                            's': 0.05493,
                            'steady_start': 817.626,
                            'tau': 183.525},
                     2500: {'B': 0.18725,
                            'build': 0.1,
                            'dt': 0.0384765,
                            'min_time': 860.274,
                            'n_total': 2705,
                            'rate': 2023200.0,
                            's': 0.02623,
                            'steady_start': 884.959,
                            'tau': 286.758}}},
    a_exponent=(-0.25, 0.25), tau_exponent=0.5, dt_exponent=-0.5, slow_mode_at_c0=True, source=MEASURED_FROM)
