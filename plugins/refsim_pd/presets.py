"""What ``pd`` brings to the core's verbs (:class:`refsim.presets.MethodPresets`): it is the default
method of a scene that names none, the first method of every preset of ``refsim reproduce`` and of
``refsim bench --work-precision`` (rank 0)."""
from refsim.presets import BenchCases, MethodPresets, PresetPart

PRESETS = MethodPresets(
    method="pd",
    rank=0,
    default=True,
    reproduce={
        "quick": PresetPart(snapshot_steps=50),      # figure 2: after 50 PD steps
        "full": PresetPart(snapshot_steps=50),
        # R/a = R/w sqrt(N) = 2, 3, 4, 5
        "resolution": PresetPart(resolution_particles=[1600, 3600, 6400, 10000]),
    },
    bench=BenchCases(
        # (concentration, N, run length in relaxation times) of the standard-error curves
        stderr={"quick": [(0.0, 900, 3.0), (0.0, 1600, 3.0), (0.15, 1024, 4.5), (0.15, 1600, 4.5)],
                "full": [(0.0, 900, 4.0), (0.0, 2500, 3.0), (0.0, 10000, 1.2), (0.15, 1024, 6.0),
                         (0.15, 2500, 4.5)]},
        # (concentration, N, length in tau, seeds) of the seed-scatter check
        seed_scatter={"quick": [(0.0, 900, 3.0, (1, 2, 3))],
                      "full": [(0.0, 900, 4.0, (1, 2, 3, 4)), (0.15, 1024, 4.5, (1, 2, 3))]},
    ),
)
