"""Redraw the committed quick figure 6 (docs/images/fig6_quick.csv: PD and SPH at N = 1600, mean +-
std over 5 seeds) with the Stokes oracle's band (refsim/data/oracle_band.json), without rerunning
the 70 runs; `refsim reproduce fig6` draws the same band beside freshly run points.

    python studies/oracle/fig6_band.py
"""
import csv
from pathlib import Path

from refsim import plots, registry
from refsim.reproduce import _oracle_band

ROOT = Path(__file__).parent.parent.parent
rows = list(csv.DictReader(open(ROOT / "docs" / "images" / "fig6_quick.csv")))
series = []
for k, m in enumerate(("pd", "sph")):
    sel = [r for r in rows if r["method"] == m]
    series.append((f"{m.upper()}, N = 1600, mean $\\pm$ std over 5 seeds", [float(r["c_placed"]) for r in sel],
                   [float(r["mu_rel"]) for r in sel], [float(r["mu_rel_std"] or 0) for r in sel], "os"[k],
                   registry.color(m, k)))
plots.relative_viscosity([("", series)], ROOT / "docs" / "images" / "fig6_quick.png",
                         "Figure 6: relative viscosity, N = 1600, 5 seeds; the band: steady Stokes flow of fresh "
                         "layouts at R/a = 10", band=_oracle_band(None))
print("wrote docs/images/fig6_quick.png")
