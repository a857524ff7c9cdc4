"""The core names no method (refsim.presets): the default method, the presets of `refsim reproduce`,
the cases of `refsim bench --work-precision` and the compiled warm-up come from the plugins'
MethodPresets, and for the installed pd + sph + analytic they are exactly those the core named before."""
from __future__ import annotations

import ast
import types
from pathlib import Path

import pytest

import refsim
from refsim import bench, checkpoint, kernels, plan, registry, reproduce
from refsim.interfaces import Method
from refsim.presets import BenchCases, MethodPresets, PresetPart

# --------------------------------------------------------------------------- today's literals
#: refsim.reproduce.PRESETS as the core wrote it before the presets came from the plugins
TODAY_PRESETS = {
    "quick": {  # fig6 in about 10 min on a 2-core machine (README has the measured time)
        "methods": ["pd", "sph"],
        "particles": 1600,              # R = w/20 is then 2 lattice spacings
        "seeds": 5,
        "concentrations": [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3],
        # per-run standard error asked; the figure's error bars are the scatter over the 5 seeds,
        # which at N = 1600 is 4-8 % for PD (the disk arrangement), so a tighter rtol buys little
        "rtol": 0.08,
        "max_time": None,               # method default (a few relaxation times)
        "init": "poiseuille",           # the paper's start; "suspension" biases PD toward (34) (see notes)
        "fig4_concentrations": [0.15, 0.3],
        "fig5_concentrations": [0.0, 0.15, 0.3],
        "fig7_particles": 3200,
        "fig7_seeds": 1,
        "snapshot_concentrations": [0.15, 0.3],
        "snapshot_steps": {"pd": 50, "sph": 0},   # figure 2: after 50 PD steps; figure 3: SPH after equilibration
        # beyond the paper: SPH with a power-law carrier (8) at c = 0 against (9)-(13); N = 900 is 30 rows
        "powerlaw_particles": 900,
        "powerlaw_indices": [0.5, 0.7, 1.0, 1.4],
        "powerlaw_forces": 4,          # body forces g0 2^(n (k - 2)), k = 0..3: v_av doubles each time
        "powerlaw_rtol": 0.01,         # the start-up transient left is rtol/4 of v_av
        # beyond the paper: the rheology above c = 0.3, n and M of (13) over a decade of body forces
        # (the method's default g times these factors), fitted seed by seed; N = 1024 has R/a = 1.6
        "rheology_particles": 1024,
        "rheology_concentrations": [0.0, 0.3, 0.4, 0.5],
        "rheology_force_factors": [0.316227766017, 1.0, 3.16227766017],
        "rheology_seeds": 3,
        "rheology_rtol": 0.08,
        # the power-law carrier (n = 0.5: a 2.5x smaller step, 60 s a run here) is in --full only: with
        # it the quick figure would take 25 min instead of about 7 on the 2-core machine
        "rheology_carriers": [{"method": "pd"}, {"method": "sph"}],
    },
    "full": {  # the paper's sizes, (30): N = 4e4, 5 seeds; figure 7 also at 8e4
        "methods": ["pd", "sph"],
        "particles": 40000,
        "seeds": 5,
        "concentrations": [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3],
        "rtol": 0.01,
        "max_time": None,
        "init": "poiseuille",           # the paper's start
        "fig4_concentrations": [0.15, 0.3],
        "fig5_concentrations": [0.0, 0.15, 0.3],
        "fig7_particles": 80000,
        "fig7_seeds": 1,
        "snapshot_concentrations": [0.15, 0.3],
        "snapshot_steps": {"pd": 50, "sph": 0},
        "powerlaw_particles": 2500,
        "powerlaw_indices": [0.5, 0.7, 1.0, 1.4],
        "powerlaw_forces": 4,
        "powerlaw_rtol": 0.01,
        "rheology_particles": 2500,
        "rheology_concentrations": [0.0, 0.3, 0.35, 0.4, 0.45, 0.5],
        "rheology_force_factors": [0.316227766017, 1.0, 3.16227766017],
        "rheology_seeds": 5,
        "rheology_rtol": 0.03,
        # a shear-thinning carrier's v_av grows as f_p^(1/n): at n = 0.5 the forces above g0 break the
        # Mach limit 0.3 of weakly compressible SPH, so its decade lies below g0
        "rheology_carriers": [{"method": "pd"}, {"method": "sph"},
                              {"method": "sph", "carrier": "power-law", "behavior_index": 0.5,
                               "force_factors": [0.1, 0.316227766017, 1.0]}],
    },
    "resolution": {  # figure 7 as a resolution study (issue 13): mu_rel(c) against R/a at R = w/20
        "methods": ["pd", "sph"],
        # R/a = R/w sqrt(N) = 2, 3, 4, 5, 7, 10 (the paper's N = 4e4 is R/a = 10)
        "resolution_particles": {"sph": [1600, 3600, 6400, 10000, 19600, 40000],
                                 "pd": [1600, 3600, 6400, 10000]},
        # the paper's own convergence check, R/a 10 -> 14 (N = 8e4) at c = 0.3: one seed, off the fit
        "resolution_check": {"sph": {"particles": [80000], "concentrations": [0.0, 0.3], "seeds": 1}},
        "seeds": 3,
        "concentrations": [0.0, 0.15, 0.3],
        "rtol": None,                   # the runs' default stopping rule (rtol 0.03)
        "max_time": None,
        "init": None,
    },
}

#: refsim.bench's tables as the core wrote them (WP_QUICK, WP_FULL, SEEDS_QUICK, SEEDS_FULL) and the
#: accuracy runs of work_precision (sph_accuracy's (N, dt_factor), quick and full)
WP_QUICK = (("pd", 0.0, 900, 3.0), ("pd", 0.0, 1600, 3.0), ("pd", 0.15, 1024, 4.5), ("pd", 0.15, 1600, 4.5),
            ("sph", 0.15, 900, 4.5), ("sph", 0.15, 1600, 4.5))
WP_FULL = (("pd", 0.0, 900, 4.0), ("pd", 0.0, 2500, 3.0), ("pd", 0.0, 10000, 1.2),
           ("pd", 0.15, 1024, 6.0), ("pd", 0.15, 2500, 4.5),
           ("sph", 0.15, 900, 6.0), ("sph", 0.15, 2500, 4.5))
SEEDS_QUICK = (("pd", 0.0, 900, 3.0, (1, 2, 3)),)
SEEDS_FULL = (("pd", 0.0, 900, 4.0, (1, 2, 3, 4)), ("pd", 0.15, 1024, 4.5, (1, 2, 3)))
ACCURACY_QUICK = (("sph", 900, None), ("sph", 1600, None))
ACCURACY_FULL = (("sph", 900, None), ("sph", 2500, None), ("sph", 900, 0.02), ("sph", 2500, 0.02))


def test_assembled_presets_are_todays():
    """Same values, same types (lists stay lists), same order of methods and of keys."""
    got = reproduce.assemble_presets(registry.presets())
    assert got == TODAY_PRESETS
    assert reproduce.PRESETS == TODAY_PRESETS
    for name, p in TODAY_PRESETS.items():
        assert list(got[name]) == list(p), name
        assert got[name]["methods"] == p["methods"] == ["pd", "sph"]
    assert got["full"]["rheology_carriers"][2]["force_factors"] == [0.1, 0.316227766017, 1.0]


def test_assembled_presets_are_copies():
    """A change made to the assembled presets in place (a test's) never reaches the plugins' data."""
    got = reproduce.assemble_presets(registry.presets())
    got["full"]["rheology_carriers"][2]["force_factors"].append(9.0)
    got["resolution"]["resolution_particles"]["sph"].append(1)
    got["resolution"]["resolution_check"]["sph"]["particles"].append(1)
    assert reproduce.assemble_presets(registry.presets()) == TODAY_PRESETS


def test_bench_tables_are_todays():
    assert bench.tables(quick=True) == {"stderr": WP_QUICK, "seed_scatter": SEEDS_QUICK, "c0_accuracy": ACCURACY_QUICK}
    assert bench.tables(quick=False) == {"stderr": WP_FULL, "seed_scatter": SEEDS_FULL, "c0_accuracy": ACCURACY_FULL}
    assert bench.throughput.__defaults__[0] is None and registry.particle_methods() == ["pd", "sph"]


def test_the_default_method_is_pd_and_the_scene_hash_is_unchanged():
    """A scene without a method runs pd, resolved when it is made: its dict, hence result.json and the
    checkpoint's scene hash, are those of a scene that names pd."""
    assert registry.default_method() == "pd"
    assert refsim.Scene().method == "pd" and refsim.make_scene().method == "pd"
    assert refsim.Scene().to_dict() == refsim.Scene(method="pd").to_dict()
    assert checkpoint.scene_hash(refsim.make_scene(concentration=0.1)) == \
        checkpoint.scene_hash(refsim.make_scene(method="pd", concentration=0.1))
    assert refsim.Scene(method=None, seed=3).replace(seed=4).method == "pd"


def test_the_study_names_stay_readable():
    """The c = 0 accuracy rows keep the study name of the committed work_precision.csv."""
    assert plan.accuracy_study("sph") == "sph_c0_accuracy"
    assert plan.is_accuracy_row({"study": "sph_c0_accuracy", "method": "sph"})
    assert not plan.is_accuracy_row({"study": "stderr", "method": "sph"})
    assert reproduce.powerlaw_method()[0] == "sph"


# --------------------------------------------------------------------------- a third method
class Third(Method):
    name = "third-test"
    description = "a test method with presets"

    def build(self, scene, rng):
        raise NotImplementedError


WARMED = []
THIRD = MethodPresets(
    method="third-test", rank=5,
    reproduce={"quick": PresetPart(snapshot_steps=7, rheology_carriers=[{}, {"carrier": "power-law",
                                                                          "behavior_index": 0.8}]),
               "resolution": PresetPart(resolution_particles=[900])},
    bench=BenchCases(stderr={"quick": [(0.15, 400, 2.0)]}, seed_scatter={"full": [(0.0, 400, 2.0, (1, 2))]}),
    warm_up=lambda: WARMED.append(1))


@pytest.fixture
def third():
    mod = types.SimpleNamespace(refsim_register_methods=refsim.hookimpl(lambda: [Third]),
                                refsim_register_presets=refsim.hookimpl(lambda: [THIRD]))
    registry.register(mod, name="third-test-plugin")
    try:
        yield mod
    finally:
        registry.unregister(mod)


def test_a_third_method_gets_every_verb_without_editing_the_core(third):
    got = reproduce.assemble_presets(registry.presets())
    assert list(registry.presets()) == ["pd", "sph", "third-test"]          # by rank
    assert got["quick"]["methods"] == ["pd", "sph", "third-test"] and got["full"]["methods"] == ["pd", "sph"]
    assert got["quick"]["snapshot_steps"]["third-test"] == 7
    assert got["quick"]["rheology_carriers"][-2:] == [{"method": "third-test"},
                                                      {"method": "third-test", "carrier": "power-law",
                                                       "behavior_index": 0.8}]
    assert got["resolution"]["resolution_particles"]["third-test"] == [900]
    assert "third-test" not in got["resolution"]["resolution_check"]
    assert bench.tables(True)["stderr"][-1] == ("third-test", 0.15, 400, 2.0)
    assert bench.tables(False)["seed_scatter"][-1] == ("third-test", 0.0, 400, 2.0, (1, 2))
    assert registry.default_method() == "pd"
    if kernels.numba_module() is not None:
        WARMED.clear()
        registry.warm_up()
        assert WARMED == [1]


def test_two_default_methods_or_presets_of_no_method_fail_loudly():
    for offer, match in ((MethodPresets(method="third-test", default=True), "both declared the default"),
                         (MethodPresets(method="no-such-method"), "which no plugin registers"),
                         (MethodPresets(method="sph"), "registered twice")):
        mod = types.SimpleNamespace(refsim_register_methods=refsim.hookimpl(lambda: [Third]),
                                    refsim_register_presets=refsim.hookimpl(lambda offer=offer: [offer]))
        registry.register(mod, name="bad-presets")
        try:
            with pytest.raises(registry.PluginError, match=match):
                registry.default_method()
        finally:
            registry.unregister(mod)
    assert registry.default_method() == "pd"


def test_no_method_is_named_in_the_core_code():
    """No string constant of the core's code (docstrings aside) is a built-in method's name, and no
    core module imports a plugin."""
    builtin = {"pd", "sph", "analytic"}
    plugins = {"refsim_pd", "refsim_sph", "refsim_analytic"}
    found = []
    for path in sorted((Path(refsim.__file__).parent).rglob("*.py")):
        tree = ast.parse(path.read_text())
        docs = {id(node.body[0].value) for node in ast.walk(tree)
                if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
                and node.body and isinstance(node.body[0], ast.Expr) and isinstance(node.body[0].value, ast.Constant)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and node.value in builtin and id(node) not in docs:
                found.append(f"{path.name}:{node.lineno}: {node.value!r}")
            modules = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            if any(m.split(".")[0] in plugins for m in modules):
                found.append(f"{path.name}:{node.lineno}: imports {modules}")
    assert not found, found
