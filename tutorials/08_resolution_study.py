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
# # Tutorial 8 — the resolution study: figure 7 against R/a, and the Stokes referee
#
# The paper says its relative viscosity is converged at R/a = 10 (figure 7). refsim ran the same
# concentrations at R/a = 2 to 10 (`studies/resolution`, committed `result.json` files; the runs
# took CPU-days) and, beside them, solved steady Stokes flow of the very same disk layouts (the
# oracle, `refsim oracle`; `studies/oracle/ratio.csv`). This tutorial reads those committed
# results — it runs nothing, so `tiny` and `small` are the same — fits the approach in a/R, and
# draws the particle methods against Stokes flow of their own disks.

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

import csv

from refsim import analysis

ROOT = Path(__file__).resolve().parents[1] if "__file__" in globals() else Path.cwd().parent
rows = [r for r in csv.DictReader(open(ROOT / "studies" / "resolution" / "fig7_resolution.csv")) if r["kind"] == "point"]
ratio = list(csv.DictReader(open(ROOT / "studies" / "oracle" / "ratio.csv")))
fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4))
for method, color in (("sph", "tab:red"), ("pd", "tab:blue")):
    for c, mark in (("0.15", "s"), ("0.3", "o")):
        pts = sorted((float(r["r_over_a"]), float(r["mu_rel"]), float(r["mu_rel_se"])) for r in rows
                     if r["method"] == method and r["concentration"] == c)
        if not pts:
            continue
        ra, mu, se = map(np.asarray, zip(*pts))
        ax.errorbar(1 / ra, mu, se, fmt=mark, color=color, label=f"{method}, c = {c}")
        if method == "sph" and len(ra) >= 3:
            fit = analysis.fit_resolution(ra, mu, se)
            print(f"SPH c = {c}: mu_rel(R/a -> inf) = {fit.mu_inf:.3f} [{fit.ci[0]:.3f}, {fit.ci[1]:.3f}] "
                  f"(chi2/dof {fit.chi2_dof:.2g}; the straight line in a/R is a model, not a law)")
for c in (0.15, 0.3):
    ax.axhline(theory.fit34(c), color="gray", ls="--", lw=0.8)
ax.set(xlabel="a / R", ylabel="mu_rel", title="figure 7 against resolution (fit (34) dashed)")
ax.legend(fontsize=7)

# %% [markdown]
# ## Against Stokes flow of the same disks
#
# Each point of the right panel is one run: its mu_rel over the oracle's mu_rel for the layout the
# run started from. 1 is Stokes flow; SPH's excess grows with R/a, PD stays near 1 (section 10 of
# `docs/theory.md` works out why).

# %%
for method, color in (("sph", "tab:red"), ("pd", "tab:blue")):
    pts = [(float(r["R_over_a"]), float(r["ratio"])) for r in ratio if r["method"] == method and r["concentration"] == "0.3"]
    if pts:
        ra, q = map(np.asarray, zip(*pts))
        bx.plot(ra, q, "o", color=color, alpha=0.7, label=f"{method}, c = 0.3")
        for x in sorted(set(ra)):
            print(f"{method} R/a = {x:g}: run / Stokes = {np.mean(q[ra == x]):.3f} over {np.sum(ra == x)} layouts")
bx.axhline(1, color="k", lw=0.8)
bx.set(xlabel="R / a", ylabel="mu_rel(run) / mu_rel(Stokes, same disks)", title="the particle methods against the oracle")
bx.legend(fontsize=7)
fig.tight_layout()
fig.savefig(OUT / "08_resolution.png", dpi=110)
print("wrote", OUT / "08_resolution.png")
