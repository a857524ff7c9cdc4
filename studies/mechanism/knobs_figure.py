"""Draw mu_rel of the suspension (c = 0.3) against the equation of state's stiffness, per layout (seed),
at R/a = 3 for two body forces and at R/a = 5, from the committed result.json files of
runs_suspension/ (suspension_knobs.py): docs/images/mechanism_knobs.png, and print the table.

    python studies/mechanism/knobs_figure.py
"""
import json
import re
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = Path(__file__).parent
K_FACTOR = {"soft": 0.5, "base": 1.0, "stiff": 2.0}
NAME = re.compile(r"^(?P<knob>\w+?)_N(?P<n>\d+)_c(?P<c>[\d.]+)_g(?P<g>[\de.+-]+)_s(?P<s>\d+)$")

runs = {}
for p in sorted((HERE / "runs_suspension").glob("*/result.json")):
    m = NAME.match(p.parent.name)
    r = json.loads(p.read_text())
    runs[(m["knob"], int(m["n"]), float(m["c"]), float(m["g"]), int(m["s"]))] = r
rel = defaultdict(dict)          # (n, g, knob) -> {seed: (mu_rel, unfinished)}
for (knob, n, c, g, s), r in runs.items():
    ref = runs.get((knob, n, 0.0, g, 0))
    if c > 0 and ref is not None:
        rel[(n, g, knob)][s] = (r["mu_eff"] / ref["mu_eff"], "max_time" in r["stopped_because"])

fig, ax = plt.subplots(figsize=(6.5, 4.2))
styles = {(3600, 2e-4): ("tab:blue", "R/a = 3, f_p = 2e-4 (the paper's)"),
          (3600, 2e-5): ("tab:red", "R/a = 3, f_p = 2e-5"), (10000, 2e-4): ("k", "R/a = 5, f_p = 2e-4")}
for (n, g), (color, label) in styles.items():
    seeds = sorted({s for k in K_FACTOR for s in rel.get((n, g, k), {})})
    for s in seeds:
        pts = [(K_FACTOR[k], *rel[(n, g, k)][s]) for k in K_FACTOR if s in rel.get((n, g, k), {})]
        if not pts:
            continue
        x, y, unf = zip(*pts)
        ax.plot(x, y, "-", color=color, alpha=0.6, label=label if s == seeds[0] else None)
        ax.scatter(x, y, color=color, marker="o", facecolors=["none" if u else color for u in unf], zorder=3)
        print(f"N = {n}, f_p = {g:g}, seed {s}: " + ", ".join(f"K x {xi:g}: {yi:.3f}{'*' if u else ''}"
                                                             for xi, yi, u in pts))
ax.set_xscale("log", base=2)
ax.set(xlabel="equation-of-state stiffness K / K_paper", ylabel="mu_rel(c = 0.3)",
       title="SPH suspension against the fluid's stiffness (one line per layout)")
ax.legend(fontsize=8)
ax.text(0.02, 0.02, "open: run reached its time cap", transform=ax.transAxes, fontsize=7)
fig.tight_layout()
out = HERE.parent.parent / "docs" / "images" / "mechanism_knobs.png"
fig.savefig(out, dpi=120)
print(f"wrote {out}")
