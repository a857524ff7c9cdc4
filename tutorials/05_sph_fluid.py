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
# # Tutorial 5 — the SPH fluid (section 3.2), and what an athermal particle fluid does at rest
#
# SPH turns the Navier–Stokes equations into particles: the density is a kernel sum (17) with the
# Lucy kernel, the pressure follows Monaghan's equation of state p = B((rho/rho0)^7 - 1) (19), and
# the viscosity is an input (the Monaghan viscous term). This tutorial draws the kernel and the
# equation of state, checks the density sum on the lattice, and then runs the fluid at a small
# body force — where it stops being Newtonian: with no thermal motion the particles sit on a
# lattice that resists shear elastically (docs/theory.md, section 10).
#
# `REFSIM_TUTORIAL_SIZE=tiny` runs 200 time units at N = 900 (seconds), `small` (default) 2000 time
# units at N = 1600 (about a minute): long enough to see the flow decay.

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

from refsim_sph import kernel
from refsim_sph.params import sph_parameters

N = 900 if SIZE == "tiny" else 1600
par = sph_parameters(N)
print(f"SPH at N = {N}: a = {par.a:.4g}, h = a_cut = {par.a_cut:.4g}, sound speed {par.v_s:.4g}, "
      f"B = {par.B:.4g}, nu = {par.nu:.4g}, t* = {par.t_star:.4g}")
print(f"density sum on the square lattice, h/a = 2.5: {kernel.lattice_density(2.5):.6f} (the nominal 1 m/a^2)")

# %% [markdown]
# ## The kernel and the equation of state

# %%
r = np.linspace(0.0, 1.0, 200) * par.a_cut
rho = np.linspace(0.97, 1.03, 200) * par.rho_nominal
fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
axes[0].plot(r / par.a, kernel.lucy(r, par.a_cut) / kernel.lucy(np.zeros(1), par.a_cut)[0])
axes[0].set(xlabel="r / a", ylabel="W(r) / W(0)", title="Lucy kernel, support 2.5 a")
axes[1].plot(rho, par.B * ((rho / par.rho_nominal) ** par.gamma - 1))
axes[1].set(xlabel="density", ylabel="pressure", title="equation of state (19), gamma = 7")

# %% [markdown]
# ## Poiseuille flow at a small force
#
# Start from the exact profile (9) at a hundredth of the paper's body force and follow the
# centre-of-mass velocity. A Newtonian fluid would keep it; the SPH fluid loses it as the lattice
# rows are strained (at the paper's force the flow rearranges the rows fast enough that this does
# not show).

# %%
g = 2e-6
res = refsim.run(method="sph", concentration=0.0, n_particles=N, seed=0, body_force=g,
                 time=200.0 if SIZE == "tiny" else 2000.0)
t, v = np.asarray(res.series["time"]), np.asarray(res.series["com_velocity"])
print(f"v_com(t = {t[-1]:.0f}) / v_com(0) = {v[-1] / v[0]:.3f} (a Newtonian fluid: 1)")
axes[2].plot(t, v / v[0])
axes[2].set(xlabel="time", ylabel="v_com / start", title=f"SPH fluid at f = {g:g}, N = {N}")
fig.tight_layout()
fig.savefig(OUT / "05_sph_fluid.png", dpi=110)
print("wrote", OUT / "05_sph_fluid.png")
