# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Tutorial 3 — writing a method plugin
#
# A refsim *method* is a plugin: a module with `@refsim.hookimpl` functions that return classes.
# The built-in `pd`, `sph` and `analytic` are registered exactly the way an outside package is.
# This tutorial walks through the example package in `tutorials/refsim-dpd/`: a Groot–Warren
# **dissipative particle dynamics** (DPD) fluid as the method `dpd`.
#
# | file | what it holds |
# | --- | --- |
# | `refsim_dpd/force.py` | `DPDForce`, one `refsim.ForceModel`: conservative + dissipative + random pair force |
# | `refsim_dpd/method.py` | `DPDMethod`, one `refsim.Method`: validate the scene, build the `Simulation` |
# | `refsim_dpd/__init__.py` | the two hooks `refsim_register_methods`, `refsim_register_force_models` |
# | `pyproject.toml` | the entry point `[project.entry-points.refsim] dpd = "refsim_dpd"` |
#
# The full guide is `docs/plugins.md`. `REFSIM_TUTORIAL_SIZE=tiny` keeps the run to seconds.

# %%
import os
import sys
from pathlib import Path

import matplotlib

if "ipykernel" not in sys.modules:
    matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import refsim
from refsim import analysis, registry, testing

SIZE = os.environ.get("REFSIM_TUTORIAL_SIZE", "small")
OUT = Path(os.environ.get("REFSIM_TUTORIAL_OUT", "tutorial_output"))
OUT.mkdir(parents=True, exist_ok=True)

# Make the example package importable without installing it (a notebook session).
HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()
try:
    import refsim_dpd
except ImportError:
    sys.path.insert(0, str(HERE / "refsim-dpd"))
    import refsim_dpd

# %% [markdown]
# ## 1. The force model
#
# For a pair closer than the cut-off rc, with e_ij = (x_i - x_j)/r, v_ij = v_i - v_j and
# w(r) = 1 - r/rc,
#
#     F_ij = [A w - gamma w^2 (e_ij . v_ij) + sigma w theta_ij / sqrt(dt)] e_ij,   sigma^2 = 2 gamma kT.
#
# A `ForceModel` declares `name`, `cutoff` and the particle `kinds` it acts between, and
# implements `add_forces(state, pairs, sel)`: it **adds** pair forces to `state.f` for the pairs
# `sel` of the neighbour list (rules 1-2 of `refsim.interfaces`). The pair loop is vectorized
# and accumulated with `refsim.forces.accumulate_component` (`np.bincount`), which gives
# Newton's third law by construction.
#
# The random numbers theta_ij are the delicate part. Drawing them from a generator in pair
# order would make them depend on how the neighbour list happens to be sorted. Instead each is a
# counter-based hash of (min(i, j), max(i, j), step, seed) — SplitMix64 on `uint64` arrays — so
# the same pair gets the same number for a given step whatever the order: the force stays
# exactly antisymmetric, and a rotated configuration gets rotated forces.

# %%
from refsim_dpd import DPDForce, pair_noise

force = DPDForce.example()
print(f"{force.name}: A = {force.A}, gamma = {force.gamma}, kT = {force.kT}, sigma = {force.sigma:.4g}, "
      f"rc = {force.cutoff}, dt = {force.dt}, acts between kinds {force.kinds}")
i, j = np.array([3, 17, 5]), np.array([17, 3, 9])
print("theta(3,17), theta(17,3), theta(5,9) at step 0:", pair_noise(i, j, step=0, seed=1))
theta = pair_noise(np.arange(100_000), np.arange(100_000) + 1, step=0, seed=1)
print(f"mean {theta.mean():+.4f}, variance {theta.var():.4f} (uniform on [-sqrt 3, sqrt 3])")

# %% [markdown]
# ## 2. The verification kit
#
# `refsim.testing.check_force_model` runs the checks every force model must pass: antisymmetry
# of a single pair at random distances and orientations (and exactly zero beyond the cut-off),
# a vanishing total force in a periodic box, momentum conserved over 100 leap-frog steps, and
# rotational invariance. It raises `AssertionError` on failure. A model tells the kit its typical
# spacing, mass and time step through the attributes `typical_spacing`, `typical_mass`, `typical_dt`.

# %%
testing.check_force_model(DPDForce.example())
testing.check_force_model(DPDForce(A_wall=40.0, gamma_wall=40.0))
print("the DPD force passes the kit")

# %% [markdown]
# Once the plugin is registered (next section), the project's own suite runs the same kit over it
# without any new test code: `tests/test_kit.py` parametrizes over `refsim.registry.force_models()`,
# so `pytest -m property` checks every installed force model.
#
# ## 3. The method
#
# `DPDMethod` has a `name` (what `--method` takes), a one-line `description`, `validate(scene)`
# — raise `refsim.SceneError(field, value, allowed)` for what this method cannot do, here any
# proppant — and `build(scene, rng)`, which returns a `refsim.Simulation`:
#
# 1. the core's channel: `refsim.channel.build_channel` (fluid lattice, two rows of fixed wall
#    particles per side; the walls take part in the DPD force, with a larger amplitude and friction
#    so the soft fluid stays out and does not slip);
# 2. Maxwell velocities at kT plus the Poiseuille profile (9) from an estimated viscosity;
# 3. the one force model, seeded from the scene's `rng` only (reproducible runs);
# 4. `refsim.simulation.LeapFrog`, the body force `body_force=g`, no thermostat (DPD is its own);
# 5. `sim.info`, a `refsim.RunInfo`: `channel_width`, `f_p`, `density`, `concentration`, `n_proppant`,
#    `min_time`, `default_max_time`, `relaxation_time`, `y_bounds`, `parameters`, ... — everything the
#    shared run loop and `result.json` need (the table in `docs/plugins.md`, section 3). A required
#    field left out or a value out of range is refused naming the field and what it is for.

# %%
print("dpd known before registering:", "dpd" in refsim.methods(), "(True only if the package is pip-installed)")

# %% [markdown]
# ## 4. Registering
#
# **In a session** (a notebook, a test): `refsim.registry.register(module)`.
#
# **As a package**: advertise the module under the entry-point group `refsim` in `pyproject.toml`
#
#     [project.entry-points.refsim]
#     dpd = "refsim_dpd"
#
# and `python -m pip install -e tutorials/refsim-dpd` — then `refsim methods` lists it, and
# `refsim run --method dpd ...` works from the shell, with no change to refsim.

# %%
registry.register(refsim_dpd, name="dpd")
for name, (cls, plugin) in sorted(registry.methods().items()):
    print(f"{name:<9} from plugin {plugin!r:<12} {cls.description}")

try:
    refsim.make_scene(method="dpd", concentration=0.1)
except refsim.SceneError as exc:
    print("\nSceneError from DPDMethod.validate:", exc)

# the method-level checks of the kit: validate refuses what it cannot run, build keeps the info
# contract, the same seed gives the same numbers, the divergence watch sees the walls
testing.check_method("dpd", bad=[{"concentration": 0.1}])
print("the DPD method passes the kit's method checks")

# %% [markdown]
# ## 5. Running it
#
# The method now runs through the same loop, observers and `Result` as the built-ins. At the
# default parameters (rc = 1, kT = 1, density 4, A = 25, gamma = 4.5) a 20 x 20 channel is
# w = 10 rc wide. The profile should be a parabola; its curvature gives the viscosity
# independently of where the no-slip planes sit: v = c0 + c1 y + c2 y^2 with c2 = -f_p / (2 mu).

# %%
if SIZE == "tiny":
    res = refsim.run(method="dpd", n_particles=400, seed=1, steps=200)
else:
    res = refsim.run(method="dpd", n_particles=400, seed=1, steps=10_000)
y = np.asarray(res.profile["y"])
v = np.asarray(res.profile["v"])
fit = analysis.fit_parabola(y - res.channel_width / 2, v)
mu_curv = -res.f_p / (2 * fit.coeffs[2])
print(f"{res.steps} steps: v_av = {res.v_av:.4g} +- {res.v_av_stderr:.2g}, mu_eff (12) = {res.mu_eff:.4g}, "
      f"mu from the curvature = {mu_curv:.4g}, mean-field estimate = {res.parameters['mu_estimate']:.4g}")
print(f"no-slip planes {fit.width:.3g} apart (nominal w = {res.channel_width:.3g})")

yy = np.linspace(fit.zeros[0], fit.zeros[1], 100) if np.all(np.isfinite(fit.zeros)) else y - res.channel_width / 2
fig, ax = plt.subplots(figsize=(5, 3.6))
ax.plot(y, v, "o", ms=4, label=f"dpd, {res.steps} steps")
ax.plot(yy + res.channel_width / 2, np.polyval(fit.coeffs[::-1], yy), "k--", lw=1, label="fitted parabola")
ax.set(xlabel="y (across the channel)", ylabel=r"$v_x$", title="DPD channel flow (example plugin)")
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "03_dpd_profile.png", dpi=120)

# %% [markdown]
# ## 6. Where to go from here
#
# * Put the package's tests next to it, or rely on the project's: `pytest -m property` runs the
#   kit over every installed force model; `tests/test_example_plugin.py` shows a full set for
#   this one (fast kernel equal to a plain loop, the fluctuation-dissipation temperature, ...).
# * Register integrators and thermostats through `refsim_register_integrators` and
#   `refsim_register_thermostats`; the kit checks time reversibility and the target temperature.
# * Unregister the session plugin with `refsim.registry.unregister(refsim_dpd)`.

# %%
registry.unregister(refsim_dpd)
print("figure written to", (OUT / "03_dpd_profile.png").resolve())
