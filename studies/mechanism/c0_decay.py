"""Draw the pure SPH fluid's centre-of-mass velocity over its Newtonian value against time, per body
force (c0_decay.csv, from the runs in this folder), and beside it the same decay with one piece of
the model changed at a time (c0_knobs.csv, from c0_knobs.py): docs/images/c0_decay.png.

    python studies/mechanism/c0_decay.py
"""
import csv
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = Path(__file__).parent
series = defaultdict(list)
for r in csv.DictReader(open(HERE / "c0_decay.csv")):
    series[(float(r["f_p"]), int(r["n_particles"]), r["run"])].append((float(r["time"]), float(r["v_com_over_newtonian"])))
fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4))
for (fp, n, run), pts in sorted(series.items(), reverse=True):
    if "c0_force" in run:
        continue
    t, v = zip(*pts)
    ax.plot(t, v, "-" if n == 1600 else "--", label=f"f_p = {fp:.2g}, N = {n}")
ax.set(xlabel="time", ylabel="v_com / Newtonian v_av (9)", title="SPH fluid, c = 0, from the exact Poiseuille profile")
ax.legend(fontsize=7)
# right: one piece of the model changed at a time (c0_knobs.py, N = 1600)
knobs = defaultdict(list)
for r in csv.DictReader(open(HERE / "c0_knobs.csv")):
    knobs[(r["knob"], float(r["f_p"]))].append((float(r["time"]), float(r["v_com_over_start"])))
colors = {"base": "k", "core_off": "tab:green", "dt_paper": "tab:olive", "disorder": "tab:cyan",
          "p_run": "tab:red", "soft": "tab:blue", "stiff": "tab:purple"}
for (knob, fp), pts in sorted(knobs.items()):
    t, v = zip(*sorted(pts))
    bx.plot(t, v, "-" if fp < 3e-6 else "--", color=colors.get(knob, "gray"), lw=1.2,
            label=f"{knob}, f_p = {fp:.2g}")
bx.set(xlabel="time", ylabel="v_com / start value", title="one knob at a time (N = 1600): K/2, 2K, p_b = 0.01 K, ...")
bx.legend(fontsize=6, ncol=2)
fig.tight_layout()
out = HERE.parent.parent / "docs" / "images" / "c0_decay.png"
fig.savefig(out, dpi=120)
print(f"wrote {out}")
