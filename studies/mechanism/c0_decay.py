"""Draw the pure SPH fluid's centre-of-mass velocity over its Newtonian value against time, per body
force (c0_decay.csv, from the runs in this folder): docs/images/c0_decay.png.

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
fig, ax = plt.subplots(figsize=(6, 4))
for (fp, n, run), pts in sorted(series.items(), reverse=True):
    if "c0_force" in run:
        continue
    t, v = zip(*pts)
    ax.plot(t, v, "-" if n == 1600 else "--", label=f"f_p = {fp:.2g}, N = {n}")
ax.set(xlabel="time", ylabel="v_com / Newtonian v_av (9)", title="SPH fluid, c = 0, from the exact Poiseuille profile")
ax.legend(fontsize=7)
fig.tight_layout()
out = HERE.parent.parent / "docs" / "images" / "c0_decay.png"
fig.savefig(out, dpi=120)
print(f"wrote {out}")
