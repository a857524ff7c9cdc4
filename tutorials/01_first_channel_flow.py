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
# # Tutorial 1 — a first channel flow
#
# We run the simplest scene of the paper: the pure fluid (proppant concentration c = 0) in
# the square channel of section 4 — periodic along the flow x, two rows of fixed particles as
# each wall, driven by a body force g along x — with the `sph` method, whose viscosity is an
# input. Then we compare what it measured with the closed forms of section 2:
#
# * the time-averaged velocity profile against the Poiseuille parabola, eq. (9) with n = 1;
# * the centre-of-mass velocity series (figure 4 of the paper), whose steady mean is v_av;
# * the effective viscosity, eq. (12), mu_eff = f_p w^2 / (12 v_av), against the prescribed one.
#
# The same run from the command line is
# `refsim run --method sph --concentration 0 --particles 2500 --seed 1 --init rest --out out/first`
# (until steady, to the default rtol = 0.03; it also draws `out/first/run.png`).
#
# This script is also a notebook (jupytext percent format). Set `REFSIM_TUTORIAL_SIZE=tiny` for
# a run of a few seconds (what the test suite does); figures go to `REFSIM_TUTORIAL_OUT`
# (default `./tutorial_output`).

# %%
import os
import sys
from pathlib import Path

import matplotlib

if "ipykernel" not in sys.modules:       # a script: draw into files only
    matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import refsim
from refsim import theory

SIZE = os.environ.get("REFSIM_TUTORIAL_SIZE", "small")
OUT = Path(os.environ.get("REFSIM_TUTORIAL_OUT", "tutorial_output"))
OUT.mkdir(parents=True, exist_ok=True)
print("installed methods:", refsim.methods())

# %% [markdown]
# ## The scene and the run
#
# A scene is a handful of validated fields (`refsim.Scene`; see `docs/user-guide.md`). `tiny`
# runs a fixed 300 steps on a 20 x 20 lattice; `small` runs 50 x 50 until the mean velocity is
# known to 3 % (relative standard error, the default `rtol`). The fluid starts at rest
# (`init="rest"`): the centre-of-mass velocity rises to its plateau over a few viscous times
# w^2 / (pi^2 nu), as in the start-up curves of the paper's figure 4, and the runner waits that
# transient out (the method's `min_time`) before it averages. (The paper's own start,
# `init="poiseuille"`, is the exact profile: at c = 0 that run is steady from its first step and
# its series is flat noise.)

# %%
if SIZE == "tiny":
    scene = dict(method="sph", concentration=0.0, n_particles=400, seed=1, init="rest", steps=300)
else:
    scene = dict(method="sph", concentration=0.0, n_particles=2500, seed=1, init="rest", until_steady=True)

res = refsim.run(**scene, out=OUT / "first_channel_flow", overwrite=True)
print(f"{res.steps} steps of dt = {res.dt:.4g}: {res.stopped_because}")

# %% [markdown]
# ## Mean velocity and effective viscosity
#
# `v_av` is the time average of the centre-of-mass velocity over the steady part of the series
# (detected automatically; `steady_from_time` says where it starts), with a standard error from
# block averaging of the correlated series. The prescribed SPH viscosity is
# `mu0 = rho nu` with nu = 0.23 a_cut v_s (see `docs/theory.md` for that reading of (32)).

# %%
w, f_p = res.channel_width, res.f_p
mu_prescribed = res.parameters["mu0"]
print(f"channel width w = {w:.4g} ({res.channel_width_definition})")
print(f"v_av   = {res.v_av:.5g} +- {res.v_av_stderr:.2g}   (steady from t = {res.steady_from_time:.4g})")
print(f"v_av from (10) with the prescribed viscosity: {theory.v_average(f_p, w, mu_prescribed):.5g}")
print(f"mu_eff = {res.mu_eff:.5g} +- {res.mu_eff_stderr:.2g}   prescribed mu = {mu_prescribed:.5g}   "
      f"ratio = {res.mu_eff / mu_prescribed:.4f}")
print(f"parabola deviation {res.parabola_deviation:.3g}, no-slip planes {res.hydrodynamic_width:.4g} apart")

# %% [markdown]
# ## The profile against eq. (9)
#
# `res.profile` holds the layer centres `y` (0 at the lower wall plane, w at the upper one),
# the time-averaged layer velocities `v` and their standard errors. `theory.poiseuille_profile`
# takes y from the centre line.

# %%
y = np.asarray(res.profile["y"])
v = np.asarray(res.profile["v"])
err = np.asarray(res.profile["v_stderr"], dtype=float)
yy = np.linspace(0.0, w, 200)
fig, ax = plt.subplots(figsize=(5, 3.6))
ax.errorbar(y, v, yerr=np.nan_to_num(err), fmt="o", ms=4, capsize=2,
            label=f"{res.method}, N = {res.scene['n_particles']}")
ax.plot(yy, theory.poiseuille_profile(yy - w / 2, w, f_p, mu_prescribed), "k--",
        label=r"(9), n = 1, prescribed $\mu$")
ax.set(xlabel="y (across the channel)", ylabel=r"$v_x$", title="time-averaged velocity profile")
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "01_profile.png", dpi=120)

# %% [markdown]
# ## The centre-of-mass velocity (figure 4)
#
# The series is in `res.series` (also `arrays.npz` beside `result.json`). The dashed line is
# v_av over the steady part, which starts at the dotted line: everything before it is the
# start-up from rest.

# %%
t, vc = res.series["time"], res.series["com_velocity"]
fig, ax = plt.subplots(figsize=(5, 3.6))
ax.plot(t, vc, lw=0.8, label="centre-of-mass velocity")
ax.axhline(res.v_av, color="k", ls="--", lw=1, label=f"v_av = {res.v_av:.4g}")
ax.axvline(res.steady_from_time, color="0.5", ls=":", lw=1, label="steady from")
ax.set(xlabel="time t", ylabel=r"$v_{x,\mathrm{com}}$", title="centre-of-mass velocity")
ax.ticklabel_format(axis="y", useOffset=False)   # plain tick labels: no offset text over the title
ax.set_ylim(bottom=0)
ax.legend(fontsize=8, loc="lower right")
fig.tight_layout()
fig.savefig(OUT / "01_com_velocity.png", dpi=120)
print("figures written to", OUT.resolve())
