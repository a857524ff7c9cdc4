"""Issue 28: does the suspension's excess over Stokes flow follow the pieces that made the pure fluid
stop at small driving?  The knobs of ``c0_knobs.py`` (the same :class:`c0_knobs.Knob` method), now on
suspensions run until steady (the default stopping rule, rtol 0.03): for each knob, body force and
seed a c = 0.3 run and the c = 0 run of the same knob and force, mu_rel = mu_eff(0.3) / mu_eff(0).

    python studies/mechanism/suspension_knobs.py --particles 3600 --forces 2e-4,2e-5 --seeds 0,1,2 \
        --knobs base,soft,stiff                      # resumable: finished runs are skipped

Writes runs_suspension/<knob>_N<N>_c<c>_g<f>_s<seed>/ (result.json committed, arrays not) and
suspension_knobs.csv (one row per run).  A stopped run resumes from its checkpoint (every 60 s).
"""
import argparse
import csv
from pathlib import Path

from c0_knobs import Knob
from refsim import runner
from refsim.runner import run_method
from refsim.scene import Scene

HERE = Path(__file__).parent
OUT = HERE / "runs_suspension"
FIELDS = ["knob", "n_particles", "concentration", "f_p", "seed", "mu_eff", "mu_eff_stderr", "time",
          "stopped_because", "cpu_seconds"]


def run(knob, n, c, g, seed, max_time, snapshots_every=None):
    out = OUT / f"{knob}_N{n}_c{c:g}_g{g:g}_s{seed}"
    show = lambda r: print(f"{out.name}: {r.progress_text()}", flush=True)   # noqa: E731
    if (out / "result.json").exists():
        return out
    if (out / runner.CHECKPOINT).exists():                  # a stopped run (checkpointed every 60 s)
        runner.resume(out, method=Knob(knob), progress=show)
        return out
    scene = Scene(method="sph", concentration=c, n_particles=n, seed=seed, body_force=g, until_steady=True,
                  max_time=max_time, snapshots_every=snapshots_every if c > 0 else None)
    run_method(Knob(knob), scene, out=out, progress=show)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=3600)
    ap.add_argument("--forces", default="2e-4")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--knobs", default="base,soft,stiff")
    ap.add_argument("--concentration", type=float, default=0.3)
    ap.add_argument("--max-time", type=float, default=None)
    ap.add_argument("--snapshots-every", type=int, default=None, help="frames for refsim animate (c > 0 runs)")
    a = ap.parse_args()
    import json
    rows = []
    for knob in a.knobs.split(","):
        for g in map(float, a.forces.split(",")):
            for c, seeds in ((0.0, [0]), (a.concentration, [int(s) for s in a.seeds.split(",")])):
                for s in seeds:
                    out = run(knob, a.particles, c, g, s, a.max_time, a.snapshots_every)
                    r = json.load(open(out / "result.json"))
                    rows.append(dict(knob=knob, n_particles=a.particles, concentration=c, f_p=g, seed=s,
                                     mu_eff=r["mu_eff"], mu_eff_stderr=r["mu_eff_stderr"], time=r["time"],
                                     stopped_because=r["stopped_because"], cpu_seconds=r.get("cpu_seconds")))
            c0 = [x["mu_eff"] for x in rows if x["knob"] == knob and x["f_p"] == g and x["concentration"] == 0]
            rel = [x["mu_eff"] / c0[0] for x in rows if x["knob"] == knob and x["f_p"] == g and x["concentration"] > 0]
            print(f"{knob:6s} N = {a.particles} f_p = {g:.3g}: mu_rel = " + ", ".join(f"{v:.3f}" for v in rel), flush=True)
    path = HERE / "suspension_knobs.csv"
    old = list(csv.DictReader(open(path))) if path.exists() else []
    new_keys = {(r["knob"], str(r["n_particles"]), str(r["concentration"]), str(r["f_p"]), str(r["seed"])) for r in rows}
    old = [r for r in old if (r["knob"], r["n_particles"], r["concentration"], r["f_p"], r["seed"]) not in new_keys]
    with open(path, "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=FIELDS)
        wr.writeheader()
        wr.writerows(old + rows)


if __name__ == "__main__":
    main()
