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
# # Tutorial 6 — the proppant model (sections 3.1, 4; eqs. (15), (29), (33))
#
# A proppant grain is a rigid disk of radius R = w/20 drawn as rings of member particles at the
# lattice spacing (a *multisphere* body, (15)): the forces on its members sum to a force and a
# torque on the disk, which moves as one rigid body. The disks are twice as dense as the fluid,
# so the suspension's density rho_s rises with the concentration c (29), and the body force is
# renormalised (33) so that the driving force per area f_p = rho_s g stays the paper's. This
# tutorial builds a channel with disks, looks at them, and checks those numbers.
#
# Building is all it does (no time steps): `tiny` at N = 900, `small` (default) at N = 3600
# (R/a = 3), a few seconds.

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

from refsim.registry import get_method
from refsim.state import FLUID, PROPPANT, WALL

N = 900 if SIZE == "tiny" else 3600
scene = refsim.make_scene(method="sph", concentration=0.15, n_particles=N, seed=1)
sim = get_method("sph").build(scene, np.random.default_rng(scene.seed))
st, bodies, info = sim.state, sim.bodies, sim.info
w = info.channel_width
R = float(bodies.radius[0])
n_members = int(np.sum(st.kind == PROPPANT))
print(f"{bodies.n} disks of R = {R:.3g} (R/a = {R / info.parameters['a']:.2g}), {n_members} member particles; "
      f"c asked {scene.concentration}, placed {info.concentration:.4f} (29)")

# %% [markdown]
# ## Density and the renormalised body force (33)
#
# The suspension's density rho_s is its mass over its area, fluid particles plus disks (each disk
# weighs rho_p pi R^2 with rho_p = 2 rho_f); the run's body force is g = g0 rho_f / rho_s, so the
# driving force per area f_p = rho_s g = rho_f g0 is the same at every c.

# %%
area = sim.box.lx * w
fluid_mass = float(np.sum(st.m[st.kind == FLUID]))
print(f"rho_s = {info.density:.4g} = (fluid mass {fluid_mass:.5g} + disk mass {float(np.sum(bodies.mass)):.5g}) "
      f"/ area {area:.5g} = {(fluid_mass + float(np.sum(bodies.mass))) / area:.4g}")
print(f"g = {sim.body_force:.4g}, f_p = rho_s g = {info.density * sim.body_force:.4g} (the paper's f_p = {info.f_p:.4g})")
print(f"disk mass {float(bodies.mass[0]):.4g} against 2 rho pi R^2 = {2 * np.pi * R ** 2:.4g}")

fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 5))
for kind, col, s in ((FLUID, "tab:blue", 2), (WALL, "k", 4), (PROPPANT, "tab:orange", 4)):
    sel = st.kind == kind
    ax.scatter(st.x[sel, 0], st.x[sel, 1], s=s, c=col, label={FLUID: "fluid", WALL: "walls", PROPPANT: "disk members"}[kind])
ax.set(aspect="equal", title=f"c = {info.concentration:.3f}, N = {N}", xlabel="x (flow)", ylabel="y")
ax.legend(fontsize=7, loc="upper right")
k = 0
cx, cy = bodies.pos[k]
near = np.hypot(st.x[:, 0] - cx, st.x[:, 1] - cy) < 2.2 * R
for kind, col in ((FLUID, "tab:blue"), (PROPPANT, "tab:orange"), (WALL, "k")):
    sel = near & (st.kind == kind)
    bx.scatter(st.x[sel, 0], st.x[sel, 1], s=18, c=col)
bx.add_patch(plt.Circle((cx, cy), R, fill=False, ls="--"))
bx.set(aspect="equal", title="one disk: rings of members, radius R dashed", xlabel="x", ylabel="y")
fig.tight_layout()
fig.savefig(OUT / "06_proppant.png", dpi=110)
print("wrote", OUT / "06_proppant.png")
