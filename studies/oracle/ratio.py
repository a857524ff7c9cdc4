"""The particle methods against Stokes flow of their own disks: every committed run at c > 0 of the
resolution study (studies/resolution), its t = 0 layout (after the method's placement and
equilibration) solved by the oracle, beside the run's own mu_rel (against the c = 0 run of the same
folder and seed).  Resumable: one JSON per run in runs/; then writes ratio.csv.

    python studies/oracle/ratio.py            # levels oracle.QUICK_LEVELS; R/a = 10 from ra10/ (full levels)
"""
import csv
import json
import subprocess
import time
from pathlib import Path

import numpy as np

from refsim import oracle

HERE = Path(__file__).parent
STUDY = HERE.parent / "resolution"


def runs():
    for res in sorted(STUDY.glob("*/runs/*/result.json")):
        d = json.loads(res.read_text())
        if d["scene"]["concentration"] > 0:
            yield res.parent, d


def reference(run_dir, d):
    """mu_eff of the c = 0 run of the same method, N and seed in the study (its own folder first), else
    the mean of that method's and N's c = 0 runs, else None."""
    seed, sc = d["scene"]["seed"], d["scene"]
    here = sorted(run_dir.parent.glob("*/result.json"))
    zeros = [json.loads(p.read_text()) for p in here + sorted(STUDY.glob("*/runs/*/result.json"))]
    zeros = [z for z in zeros if z["scene"]["concentration"] == 0 and z["scene"]["method"] == sc["method"]
             and z["scene"]["n_particles"] == sc["n_particles"]]
    same = [z["mu_eff"] for z in zeros if z["scene"]["seed"] == seed]
    if same:
        return same[0]
    return float(np.mean([z["mu_eff"] for z in zeros])) if zeros else None


def main():
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip()
    (HERE / "runs").mkdir(exist_ok=True)
    rows = []
    for run_dir, d in runs():
        key = f"{run_dir.parent.parent.name}__{run_dir.name}"
        f = HERE / "runs" / f"{key}.json"
        full = HERE / "ra10" / f"{run_dir.name}.json"
        if not f.exists():
            if d["scene"]["n_particles"] == 40000 and full.exists():
                o = json.loads(full.read_text())
                o = {"mu_rel": o["mu_rel"], "error": o["error"], "levels": [r["cells_per_radius"] for r in o["levels"]],
                     "cpu_seconds": o["cpu_seconds"], "n_disks": o["n_disks"]}
            else:
                t = time.process_time()
                lay = oracle.layout_from_run(run_dir)
                r = oracle.mu_rel(lay, levels=oracle.QUICK_LEVELS)
                o = {"mu_rel": r.mu_rel, "error": r.error, "levels": list(oracle.QUICK_LEVELS),
                     "cpu_seconds": time.process_time() - t, "n_disks": r.n_disks}
            o["commit"] = commit
            f.write_text(json.dumps(o))
        o = json.loads(f.read_text())
        mu0 = reference(run_dir, d)
        mu_rel = d["mu_eff"] / mu0 if mu0 else float("nan")
        r_over_a = 0.05 * np.sqrt(d["scene"]["n_particles"])
        rows.append([key, d["scene"]["method"], f"{r_over_a:g}", d["scene"]["concentration"], d["scene"]["seed"],
                     f"{mu_rel:.4f}", f"{o['mu_rel']:.4f}", f"{o['error']:.4f}", f"{mu_rel / o['mu_rel']:.4f}",
                     d["stopped_because"].startswith("steady")])
        print(*rows[-1], flush=True)
    with open(HERE / "ratio.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run", "method", "R_over_a", "concentration", "seed", "mu_rel_method", "mu_rel_stokes",
                    "stokes_error", "ratio", "steady"])
        w.writerows(rows)


if __name__ == "__main__":
    main()
