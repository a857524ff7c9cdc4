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
# # Tutorial 2 — relative viscosity against proppant concentration (figure 6)
#
# The paper's main result is the relative viscosity mu_s(c) / mu_s(0) of the suspension against
# the proppant area fraction c, compared with Einstein's law (1) in 2D, 1 + 2c, and fitted by
# (34), 1 + 2c + 28.5 c^3. Here we run a (very) small version of that study:
# a few concentrations x a few seeds with one method, then
#
# * mu_rel = mu_eff(c) / <mu_eff(0)> per seed, its mean and standard deviation over seeds
#   (the paper's error bars),
# * the least-squares k of 1 + 2c + k c^3 (the form of (34)).
#
# From the command line the same study is
# `refsim sweep --method sph --concentrations 0,0.05,0.1,0.15,0.2 --seeds 3 --particles 1600 --rtol 0.05 --out out/sweep`
# followed by `refsim fit out/sweep` and `refsim plot out/sweep` (the `small` size below).
#
# **Sizes.** `REFSIM_TUTORIAL_SIZE=tiny` (the test suite) runs c = 0 and 0.15 x 2 seeds, 200 steps
# per run, so the script finishes in seconds: far too short for the disks to rearrange, so its
# numbers only show the plumbing. `small` (default) runs five concentrations x 3 seeds until steady
# with 5 % accuracy (up to half a minute per run with disks). The paper's
# sizes are `refsim reproduce fig6 --full` (N = 4e4, 5 seeds: days). `REFSIM_TUTORIAL_METHOD`
# picks the method (default `sph`; `pd` works the same way).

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
from refsim import theory

SIZE = os.environ.get("REFSIM_TUTORIAL_SIZE", "small")
METHOD = os.environ.get("REFSIM_TUTORIAL_METHOD", "sph")
OUT = Path(os.environ.get("REFSIM_TUTORIAL_OUT", "tutorial_output"))
OUT.mkdir(parents=True, exist_ok=True)

# A disk of R = w / 20 needs R >= 1.5 member spacings: N >= 900 for SPH, 931 for PD (961 = 31^2 suits both)
if SIZE == "tiny":
    CONCENTRATIONS, SEEDS, N, RUN = [0.0, 0.15], 2, 961, dict(steps=200)
else:
    CONCENTRATIONS, SEEDS, N, RUN = [0.0, 0.05, 0.1, 0.15, 0.2], 3, 1600, dict(until_steady=True, rtol=0.05)

# %% [markdown]
# ## The sweep
#
# `refsim.sweep.sweep` runs every (concentration, seed) pair into its own folder
# `OUT/sweep/runs/<method>_c<c>_N<N>_gdef_s<seed>/` on a pool of worker processes, writes
# `summary.csv` and returns its rows. Re-running the same sweep only runs what is missing, so
# an interrupted study resumes. (Without the sweep module, the loop below does the same.)

# %%
try:
    from refsim.sweep import fit_cubic, sweep
except ImportError:                          # older refsim: a plain loop over refsim.run
    sweep = fit_cubic = None

if sweep is not None:
    rows = sweep(METHOD, CONCENTRATIONS, SEEDS, out=OUT / "sweep", particles=[N], workers=1,
                 overwrite=True, progress=False, **RUN)
    c_placed = np.array([r["c_placed"] for r in rows])
    mu_rel = np.array([r["mu_rel"] for r in rows])
    mu_std = np.array([r["mu_rel_std"] for r in rows])
else:
    mu = {c: [refsim.run(method=METHOD, concentration=c, n_particles=N, seed=s, **RUN) for s in range(SEEDS)]
          for c in CONCENTRATIONS}
    mu0 = np.mean([r.mu_eff for r in mu[0.0]])
    c_placed = np.array([np.mean([r.concentration for r in mu[c]]) for c in CONCENTRATIONS])
    mu_rel = np.array([np.mean([r.mu_eff / mu0 for r in mu[c]]) for c in CONCENTRATIONS])
    mu_std = np.array([np.std([r.mu_eff / mu0 for r in mu[c]], ddof=1) for c in CONCENTRATIONS])

for c, m, s in zip(c_placed, mu_rel, mu_std):
    print(f"c = {c:.3f}   mu_rel = {m:.4f} +- {s:.4f}   Einstein (1): {theory.einstein(c):.4f}   "
          f"fit (34): {theory.fit34(c):.4f}")

# %% [markdown]
# ## The fit of (34)
#
# With the Einstein slope 2 fixed, only k in 1 + 2c + k c^3 is fitted (generalised least squares
# with the seed scatter as weights, the points sharing the c = 0 reference). The paper found
# k = 28.5 at N = 4e4.

# %%
if fit_cubic is not None:
    fit = fit_cubic(rows)
    k, k_err = fit["k"], fit["k_err"]
else:
    x, yv = c_placed[1:] ** 3, mu_rel[1:] - 1 - 2 * c_placed[1:]
    k, k_err = float(x @ yv / (x @ x)), float("nan")
print(f"k = {k:.4g} +- {k_err:.2g}   (paper: 28.5)")

# %%
cc = np.linspace(0.0, max(0.3, c_placed.max()), 100)
fig, ax = plt.subplots(figsize=(5, 3.8))
ax.errorbar(c_placed, mu_rel, yerr=np.nan_to_num(mu_std), fmt="o", ms=5, capsize=3, mfc="none",
            label=f"{METHOD}, N = {N}, {SEEDS} seeds (mean +- std)")
ax.plot(cc, theory.einstein(cc), "k-", lw=1, label="Einstein 2D (1): 1 + 2c")
ax.plot(cc, theory.fit34(cc), "k--", lw=1, label="paper's fit (34): 1 + 2c + 28.5 c$^3$")
if np.isfinite(k):
    ax.plot(cc, 1 + 2 * cc + k * cc ** 3, ":", color="tab:red", label=f"this fit: k = {k:.3g}")
ax.set(xlabel="proppant concentration c", ylabel=r"$\mu_s(c) / \mu_s(0)$",
       title=f"relative viscosity ({SIZE} run)")
ax.legend(fontsize=7)
fig.tight_layout()
fig.savefig(OUT / "02_relative_viscosity.png", dpi=120)
print("figure written to", (OUT / "02_relative_viscosity.png").resolve())
