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
# # Tutorial 7 — Poiseuille flow and the profile fit (section 2, eqs. (9)–(13))
#
# For a power-law fluid mu = M gamma_dot^(n - 1) (8) driven by the force per area f_p between
# walls a distance w apart, the steady profile is (9), its maximum and mean are (10)–(11), and a
# measured mean velocity defines the effective viscosity (12) mu_eff = f_p w^2 / (12 v_av). This
# tutorial draws the closed forms, checks them against each other numerically, then fits a
# parabola to a measured SPH profile — the Newtonian test the paper applies to suspensions
# (section 4) — and reads mu_eff from it.
#
# `tiny`: 300 steps at N = 900; `small` (default): until steady at N = 1600 (under a minute).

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

w, f_p, M = 60.0, 2e-4, 0.4225
y = np.linspace(-w / 2, w / 2, 401)
fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4))
for n in (0.5, 1.0, 1.5):
    v = theory.poiseuille_profile(y, w, f_p, M, n)
    mean_num = np.trapezoid(v, y) / w
    print(f"n = {n}: v_m = {theory.v_max(f_p, w, M, n):.5g}, v_av (10) = {theory.v_average(f_p, w, M, n):.5g}, "
          f"numerical mean of (9) = {mean_num:.5g}")
    ax.plot(y, v / v.max(), label=f"n = {n}")
ax.set(xlabel="y - w/2", ylabel="v / v_m", title="profiles (9) of a power-law fluid")
ax.legend()
print(f"Newtonian check: (12) on the v_av of (10) gives mu = {theory.effective_viscosity(f_p, w, theory.v_average(f_p, w, M)):.6g} (M = {M})")

# %% [markdown]
# ## A measured profile and its parabola
#
# `refsim.analysis.fit_parabola` fits v = v_max (1 - (2 y / w_h)^2) to the layer velocities: its
# zeros give the hydrodynamic width w_h, its residual the deviation from (9) that the paper uses to
# call a suspension Newtonian.

# %%
from refsim import analysis

scene = dict(method="sph", concentration=0.15, n_particles=900 if SIZE == "tiny" else 1600, seed=1)
scene.update(steps=300) if SIZE == "tiny" else scene.update(until_steady=True, rtol=0.05)
res = refsim.run(**scene)
yl, vl = np.asarray(res.profile["y"]), np.asarray(res.profile["v"])
fit = analysis.fit_parabola(yl - res.channel_width / 2, vl)
print(f"c = {res.concentration:.3f}: v_max = {fit.v_max:.4g}, deviation {fit.deviation:.3g}, "
      f"mu_eff = {res.mu_eff:.4g} +- {res.mu_eff_stderr:.2g} (12)")
bx.plot(yl, vl, "o", label="SPH layers")
yy = np.linspace(0, res.channel_width, 200)
bx.plot(yy, fit.v_max * (1 - (2 * (yy - res.channel_width / 2) / res.hydrodynamic_width) ** 2), "-", label="fitted parabola")
bx.set(xlabel="y", ylabel="v_x", title=f"SPH, c = {res.concentration:.2f}: the Newtonian test")
bx.legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "07_poiseuille.png", dpi=110)
print("wrote", OUT / "07_poiseuille.png")
