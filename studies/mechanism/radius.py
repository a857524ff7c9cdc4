"""Which hydrodynamic radius R + delta makes Stokes flow of an SPH run's own disks as viscous as the
run?  For the committed SPH runs at c = 0.3 and R/a = 5 and 10 (studies/resolution), the oracle's
mu_rel of the run's t = 0 layout with delta / a = 0, 0.25, 0.5, 0.75, 1 (disks whose grown surfaces
touch are bonded, bond_gap = 2 delta) and the delta at which it meets the run's mu_rel (linear
interpolation).  Resumable (radius.json).

    python studies/mechanism/radius.py
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from refsim import oracle

HERE = Path(__file__).parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "oracle"))
from ratio import reference  # noqa: E402  (the c = 0 reference of a run, as ratio.py takes it)

RUNS = sorted((ROOT / "resolution").glob("sph_N10000/runs/sph_c0.3_*")) + \
    sorted((ROOT / "resolution").glob("sph_N40000_warm_s*/runs/sph_c0.3_*"))
FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)


def main():
    out = HERE / "radius.json"
    done = json.loads(out.read_text()) if out.exists() else {}
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip()
    for run in RUNS:
        d = json.loads((run / "result.json").read_text())
        if d["stopped_because"].startswith("reached max_time"):
            continue
        key = f"{run.parent.parent.name}/{run.name}"
        entry = done.setdefault(key, {"commit": commit})
        a = float(d["parameters"]["a"])
        entry["a"], entry["R_over_a"] = a, 0.05 * d["channel_width"] / a
        entry["mu_rel_sph"] = d["mu_eff"] / reference(run, d)
        lay = None
        for f in FRACTIONS:
            k = f"{f:g}"
            if k in entry.get("oracle", {}):
                continue
            lay = lay or oracle.layout_from_run(run)
            delta = f * a
            r = oracle.mu_rel(lay, levels=oracle.QUICK_LEVELS, radius_offset=delta,
                              bond_gap=2 * delta if delta > 0 else None)
            entry.setdefault("oracle", {})[k] = {"mu_rel": r.mu_rel, "error": r.error,
                                                 "bodies": int(oracle.clusters(lay, 2 * delta if delta else None,
                                                                               delta).max()) + 1}
            out.write_text(json.dumps(done, indent=1))
            print(key, f"delta = {f:g} a:", f"{r.mu_rel:.4f}", flush=True)
        fr = np.array(FRACTIONS)
        mu = np.array([entry["oracle"][f"{f:g}"]["mu_rel"] for f in FRACTIONS])
        entry["delta_over_a"] = float(np.interp(entry["mu_rel_sph"], mu, fr, left=np.nan, right=np.nan))
        out.write_text(json.dumps(done, indent=1))
        print(key, f"SPH {entry['mu_rel_sph']:.4f}: delta = {entry['delta_over_a']:.3f} a", flush=True)


if __name__ == "__main__":
    main()
