"""The oracle's band of figure 6: mu_rel of fresh layouts of refsim's generator (R = w/20, R/a = 10,
rho_p = 2 rho_f), per concentration, in Stokes flow.  Resumable: one JSON per layout in band/.

    python studies/oracle/band.py [N_LAYOUTS]      # default 30 per concentration

then writes refsim/data/oracle_band.json (the mean, n and the standard error across layouts)."""
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from refsim import oracle

HERE = Path(__file__).parent
CONCENTRATIONS = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3)
LEVELS = oracle.QUICK_LEVELS


def levels(c):
    """Coarser levels where the mesh error is small anyway (c <= 0.15: below 1e-3 of mu_rel; they
    cost most there, having the most fluid nodes)."""
    return (8, 10, 12, 16) if c <= 0.15 else LEVELS


def main(n_layouts=30):
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip()
    for seed in range(n_layouts):
        for c in CONCENTRATIONS:
            f = HERE / "band" / f"c{c:g}_s{seed}.json"
            if f.exists():
                continue
            t = time.process_time()
            lay = oracle.fresh_layout(c, seed)
            r = oracle.mu_rel(lay, levels=levels(c))
            d = {"concentration": c, "c_placed": lay.concentration, "seed": seed, "n_disks": len(lay.centres),
                 "mu_rel": r.mu_rel, "error": r.error, "finest": r.levels[-1]["mu_rel"], "levels": list(levels(c)),
                 "cpu_seconds": time.process_time() - t, "commit": commit}
            tmp = f.with_suffix(".tmp")
            tmp.write_text(json.dumps(d))
            tmp.replace(f)
            print(f"c = {c:g} seed {seed}: mu_rel {r.mu_rel:.4f} +- {r.error:.4f} ({d['cpu_seconds']:.1f} CPU-s)",
                  flush=True)
    aggregate()


def aggregate():
    pts = []
    for c in CONCENTRATIONS:
        rs = [json.loads(f.read_text()) for f in sorted((HERE / "band").glob(f"c{c:g}_s*.json"))]
        if not rs:
            continue
        mu = np.array([r["mu_rel"] for r in rs])
        pts.append({"concentration": c, "c_placed": float(np.mean([r["c_placed"] for r in rs])),
                    "mu_rel": float(mu.mean()), "std": float(mu.std(ddof=1)) if len(mu) > 1 else None,
                    "stderr": float(mu.std(ddof=1) / np.sqrt(len(mu))) if len(mu) > 1 else None,
                    "n": len(mu), "mesh_error": float(np.mean([r["error"] for r in rs])),
                    "cpu_seconds": float(sum(r["cpu_seconds"] for r in rs))})
    doc = {"what": "mu_rel of fresh layouts of refsim's generator in steady Stokes flow (refsim oracle)",
           "geometry": "R = w/20, L = w = 60, R/a = 10 (gaps a/2), rho_p = 2 rho_f, free disks",
           "levels": {f"{c:g}": list(levels(c)) for c in CONCENTRATIONS}, "error": "stderr: the standard deviation across layouts / sqrt(n); "
           "mesh_error: the mean extrapolation correction of one layout",
           "command": "python studies/oracle/band.py", "points": pts}
    out = HERE.parent.parent / "refsim" / "data" / "oracle_band.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    if sys.argv[1:] == ["--aggregate"]:
        aggregate()
    else:
        main(int(sys.argv[1]) if sys.argv[1:] else 30)
