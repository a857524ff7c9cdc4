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
# # Tutorial 4 — the particle-dynamics fluid and its calibration (sections 3.1, 3.3)
#
# In particle dynamics (PD) the fluid is made of particles that interact by the spline pair force
# (14): repulsive inside the lattice spacing a, attractive out to the cut-off 2.1 a, zero beyond.
# A Berendsen thermostat (16) acting in stripes along the flow keeps the temperature kT = 1.5 D
# without touching the mean flow. The viscosity is *not* an input: it is what the particles do, so
# it has to be measured (the paper calibrates it in Poiseuille flow) and it scales with N by
# (21)–(28). This tutorial draws the force, prints the parameters and their scaling, and measures
# the viscosity of a small PD channel against refsim's calibration.
#
# `REFSIM_TUTORIAL_SIZE=tiny` runs 300 steps (seconds; the number then shows the plumbing only),
# `small` (default) runs N = 1600 until v_av is known to 5 % (about a minute).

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

from refsim.forces import SplineForce
from refsim_pd import params as pd

N = 900 if SIZE == "tiny" else 1600
par = pd.pd_parameters(N)
print(f"PD at N = {N}: a = {par.a:.4g}, m = {par.m:.4g}, f = {par.f:.4g}, cut-off = {par.a_cut:.4g}, "
      f"t* = {par.t_star:.4g}, dt = {par.dt:.4g}, kT = {par.kT:.4g}")

# %% [markdown]
# ## The spline force (14) and the scaling laws (21)–(28)
#
# The force is a function of r/a; f sets its strength. Across N the box side stays w = 60 and
# the spacing, mass and force constant scale so that the sound speed and the Reynolds number stay
# put (section 3.3): `refsim.theory.scale_pd`.

# %%
force = SplineForce(a=par.a, f=par.f, cutoff=par.a_cut)
r = np.linspace(0.6 * par.a, 1.05 * par.a_cut, 400)
for n1 in (1600, 10_000, 40_000):
    s = theory.scale_pd(par.a, par.m, par.f, par.g0, N, n1)
    print(f"N = {n1:>6}: a = {float(s['a']):.4g}, m = {float(s['m']):.4g}, f = {float(s['f']):.4g}, "
          f"g = {float(s['g']):.4g}")

# %% [markdown]
# ## Measuring the viscosity in Poiseuille flow
#
# Drive the pure fluid (c = 0) with the body force and read mu_eff = f_p w^2 / (12 v_av) (12).
# refsim's calibration `refsim_pd.params.mu_pd(N)` is the viscosity measured this way at N = 2500
# and scaled by (28); a fresh measurement should agree within its error bar.

# %%
scene = dict(method="pd", concentration=0.0, n_particles=N, seed=1)
scene.update(steps=300) if SIZE == "tiny" else scene.update(until_steady=True, rtol=0.05)
res = refsim.run(**scene)
mu_cal = pd.mu_pd(N)
print(f"mu_eff = {res.mu_eff:.4g} +- {res.mu_eff_stderr:.2g} (12); calibration mu_pd({N}) = {mu_cal:.4g}; "
      f"ratio {res.mu_eff / mu_cal:.3f}")

fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.8))
ax.plot(r / par.a, force.magnitude(r) / par.f)
ax.axhline(0, color="k", lw=0.5)
fmin = float(np.min(force.magnitude(r) / par.f))
ax.set_ylim(1.5 * fmin, -6 * fmin)          # the attractive well, not only the repulsive core
ax.set(xlabel="r / a", ylabel="force / f", title="spline pair force (14)")
y = np.asarray(res.profile["y"])
ax2 = bx
ax2.plot(y, res.profile["v"], "o", label="PD layers")
w = res.channel_width
ax2.plot(y, theory.poiseuille_profile(y - w / 2, w, res.f_p, res.mu_eff), "-", label=f"(9) with mu_eff = {res.mu_eff:.3g}")
ax2.set(xlabel="y", ylabel="v_x", title=f"PD Poiseuille flow, N = {N}")
ax2.legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "04_pd_fluid.png", dpi=110)
print("wrote", OUT / "04_pd_fluid.png")
