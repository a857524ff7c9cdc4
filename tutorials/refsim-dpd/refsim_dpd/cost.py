"""What ``refsim run --method dpd --rtol R`` plans from: the DPD method's cost model.

A plugin declares its own (``Method.cost_model``, :class:`refsim.plan.CostModel`) exactly as the
built-ins do.  ``measured`` is the end of one seed-1 standard-error curve per N, measured with the
core's own tools on the project's 2-core machine (one core, 4 relaxation times each, 30 CPU s)::

    from refsim import bench, plan
    rows = bench.stderr_curve("dpd", 0.0, 400, seed=1) + bench.stderr_curve("dpd", 0.0, 900, seed=1)
    plan.table_from_rows(rows)

Beyond the measured N: the lattice spacing and rc are fixed, so w ~ sqrt(N) and the viscous time
tau = w^2 rho / (pi^2 mu) ~ N; the time step is fixed (no t*); the noise is thermal with the
relative spread s of v_av about fixed (v_av ~ g w^2 ~ N^-1/2 like std(v) ~ sqrt(kT / M)), so
A = s sqrt(2 tau) ~ N^1/2.  c = 0 only (the method has no proppant).
"""
from refsim.plan import CostModel

COST_MODEL = CostModel(
    measured={0.0: {400: {"B": 0.47706, "build": 0.0, "dt": 0.02, "min_time": 22.6251, "n_total": 480,
                          "rate": 793100.0, "s": 0.06944, "steady_start": 101.84, "tau": 45.2502},
                    900: {"B": 0.23191, "build": 0.0, "dt": 0.02, "min_time": 50.9065, "n_total": 1020,
                          "rate": 853500.0, "s": 0.04882, "steady_start": 55.12, "tau": 101.813}}},
    a_exponent=(0.5, 0.5), tau_exponent=1.0, dt_exponent=0.0, slow_mode_at_c0=True,
    source="refsim.bench.stderr_curve, seed 1, N = 400 and 900, 2-core machine, one core")
