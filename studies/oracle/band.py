"""The oracle's band of figure 6: mu_rel of fresh layouts of refsim's generator (R = w/20, R/a = 10,
rho_p = 2 rho_f), per concentration, in Stokes flow.  Resumable: one JSON per layout in band/.

    python studies/oracle/band.py [N_LAYOUTS [N_COARSE]]   # default 30 and 0 per concentration

N_LAYOUTS layouts each extrapolated in the mesh (R/h = 12-24, ~13 CPU-s), then N_COARSE layouts
(seeds 0, 1, ...: the first N_LAYOUTS are the same layouts) on one mesh R/h = 8 (~0.5 CPU-s, one CSV
row each in band/coarse_c<c>.csv).  Then writes refsim/data/oracle_band.json: per concentration the
control-variate mean (refsim.oracle.control_variate_mean: the coarse mean over N_COARSE layouts plus
the mean fine - coarse difference over N_LAYOUTS) and its standard error across layouts, beside the
plain mean of the fine layouts."""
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
#: the control variate's one mesh, cells per radius
COARSE = 8


def levels(c):
    """Coarser levels where the mesh error is small anyway (c <= 0.15: below 1e-3 of mu_rel; they
    cost most there, having the most fluid nodes)."""
    return (8, 10, 12, 16) if c <= 0.15 else LEVELS


def main(n_layouts=30, n_coarse=0):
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
    for seed in range(n_coarse):
        for c in CONCENTRATIONS:
            f = HERE / "band" / f"coarse_c{c:g}.csv"
            done = _coarse(f)
            if seed in done:
                continue
            t = time.process_time()
            row, *_ = oracle.level_mu_rel(oracle.fresh_layout(c, seed), COARSE)
            new = not f.exists()
            with open(f, "a") as fh:               # one whole line per layout: a killed run loses at most one
                if new:
                    fh.write("seed,mu_rel,cpu_seconds,commit\n")
                fh.write(f"{seed},{float(row['mu_rel'])!r},{time.process_time() - t:.3f},{commit}\n")
            if seed % 50 == 0:
                print(f"coarse c = {c:g} seed {seed}: {row['mu_rel']:.4f}", flush=True)
    aggregate()


def _coarse(path) -> dict:
    """seed -> (mu_rel, cpu_seconds) of a coarse CSV (a torn last line is skipped: it is redone)."""
    out = {}
    if path.exists():
        for line in path.read_text().splitlines()[1:]:
            parts = line.split(",")
            try:
                out[int(parts[0])] = (float(parts[1]), float(parts[2]))
            except (ValueError, IndexError):
                continue
    return out


def aggregate():
    pts = []
    for c in CONCENTRATIONS:
        rs = [json.loads(f.read_text()) for f in sorted((HERE / "band").glob(f"c{c:g}_s*.json"))]
        if not rs:
            continue
        rs.sort(key=lambda r: r["seed"])
        mu = np.array([r["mu_rel"] for r in rs])
        pt = {"concentration": c, "c_placed": float(np.mean([r["c_placed"] for r in rs])),
              "mu_rel": float(mu.mean()), "std": float(mu.std(ddof=1)) if len(mu) > 1 else None,
              "stderr": float(mu.std(ddof=1) / np.sqrt(len(mu))) if len(mu) > 1 else None,
              "n": len(mu), "n_coarse": 0, "mesh_error": float(np.mean([r["error"] for r in rs])),
              "cpu_seconds": float(sum(r["cpu_seconds"] for r in rs))}
        coarse = _coarse(HERE / "band" / f"coarse_c{c:g}.csv")
        seeds = [r["seed"] for r in rs]
        N = 0
        while N in coarse:
            N += 1                                  # the coarse seeds 0 .. N-1, no hole
        if len(mu) > 1 and seeds == list(range(len(mu))) and N >= len(mu):
            values = [coarse[s][0] for s in range(N)]
            m, se = oracle.control_variate_mean(mu, values[:len(mu)], values)
            d = mu - np.array(values[:len(mu)])
            pt.update(fine_mean=pt["mu_rel"], fine_stderr=pt["stderr"], mu_rel=m, stderr=se, n_coarse=N,
                      coarse_correlation=float(np.corrcoef(mu, values[:len(mu)])[0, 1]),
                      coarse_std=float(np.std(values, ddof=1)), difference_std=float(d.std(ddof=1)),
                      cpu_seconds=pt["cpu_seconds"] + sum(coarse[s][1] for s in range(N)))
        pts.append(pt)
    doc = {"what": "mu_rel of fresh layouts of refsim's generator in steady Stokes flow (refsim oracle)",
           "geometry": "R = w/20, L = w = 60, R/a = 10 (gaps a/2), rho_p = 2 rho_f, free disks",
           "levels": {f"{c:g}": list(levels(c)) for c in CONCENTRATIONS}, "coarse_level": COARSE,
           "error": "mu_rel, stderr: with n_coarse > 0 the control-variate mean (refsim.oracle.control_variate_mean: "
           "the R/h = 8 mean over n_coarse layouts + the mean extrapolated - R/h = 8 difference over the n fine "
           "layouts, seeds 0 .. n-1 of both) and its standard error across layouts; fine_mean, fine_stderr: the "
           "plain mean of the n fine layouts, std / sqrt(n); mesh_error: the mean extrapolation correction of one "
           "layout",
           "command": "python studies/oracle/band.py 30 1000", "points": pts}
    out = HERE.parent.parent / "refsim" / "data" / "oracle_band.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    if sys.argv[1:] == ["--aggregate"]:
        aggregate()
    else:
        main(*(int(a) for a in sys.argv[1:3]))
