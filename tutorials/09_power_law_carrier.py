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
# # Tutorial 9 — beyond the paper: a power-law carrier (eq. (8))
#
# The paper derives the profiles of a power-law fluid (9)–(13) but simulates only a Newtonian one.
# SPH prescribes its viscosity, so it can carry mu = M gamma_dot^(n - 1) directly
# (`carrier="power-law"`, `behavior_index=n`; PD cannot: its viscosity is what its particles do).
# This tutorial runs a shear-thinning carrier (n = 0.5) and compares its profile with (9), then
# reads the behaviour index back from v_av at two body forces through (13).
#
# `tiny`: 300 steps at N = 400; `small` (default): until steady at N = 900 (one to two minutes).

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

n = 0.5
N = 400 if SIZE == "tiny" else 900
forces = (2e-4, 4e-4)
runs = []
M = None            # the first run's consistency (by default the Newtonian wall viscosity), then held
for g in forces:
    scene = dict(method="sph", concentration=0.0, n_particles=N, seed=0, carrier="power-law",
                 behavior_index=n, body_force=g, consistency=M)
    scene.update(steps=300) if SIZE == "tiny" else scene.update(until_steady=True, rtol=0.05)
    runs.append(refsim.run(**scene))
    M = runs[0].parameters["consistency"]
    print(f"f = {g:g}, M = {runs[-1].parameters['consistency']:.4g}: v_av = {runs[-1].v_av:.5g} +- "
          f"{runs[-1].v_av_stderr:.2g}")

# %% [markdown]
# ## The profile against (9), and n from (13)
#
# (13): ln v_av = (1/n) ln f_p + const at a fixed consistency M, so two forces give
# n = ln(f2/f1) / ln(v2/v1). (The default M is matched to the force's wall shear rate, which is why
# the second run is given the first one's M.)

# %%
res = runs[0]
w = res.channel_width
M = res.parameters["consistency"]
y = np.asarray(res.profile["y"])
fig, ax = plt.subplots(figsize=(6, 4))
ax.plot(y, res.profile["v"], "o", label=f"SPH, n = {n}")
yy = np.linspace(0, w, 200)
ax.plot(yy, theory.poiseuille_profile(yy - w / 2, w, res.f_p, M, n), "-", label="(9)")
ax.plot(yy, theory.poiseuille_profile(yy - w / 2, w, res.f_p, theory.effective_viscosity(res.f_p, w, res.v_av), 1.0),
        ":", label="a parabola of the same v_av")
ax.set(xlabel="y", ylabel="v_x", title=f"power-law carrier n = {n}, N = {N}")
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "09_power_law.png", dpi=110)
n_fit = np.log(forces[1] / forces[0]) / np.log(runs[1].v_av / runs[0].v_av)
print(f"n from (13) over two forces: {n_fit:.3f} (carrier: {n})")
print("wrote", OUT / "09_power_law.png")
