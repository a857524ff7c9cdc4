"""Issue 28, the carrier's own decay: which piece of the SPH model makes the pure fluid (c = 0)
lose its Poiseuille flow at small driving?  One knob at a time, everything else the paper's:

    base       the model as refsim runs it (the runs of c0_decay/, repeated here for the same code)
    core_off   the core potential (20) switched off (f_core = 0)
    p_run      the run's mean pressure raised from 0 to 0.01 K (a background pressure)
    dt_paper   the paper's step 0.02 t* instead of the default (~0.074 t* at N = 1600)
    disorder   fluid sites displaced by uniform +-0.25 a, then equilibrated as the suspension's fluid is
               (section 4), before the start: a glass, not a lattice
    soft, stiff  the equation of state's stiffness K = gamma B halved / doubled (sound speed / sqrt 2,
               * sqrt 2): a stress of the particle structure scales with K, a viscous one does not

Each run: N = 1600 (R/a = 2), t = 2000, from the exact profile (9), at the body forces where the
decay is largest.  Writes runs/<knob>_g<f>/result.json + arrays.npz (this folder's runs/ arrays are
not committed) and c0_knobs.csv: v_com(t) over its start value (the Newtonian v_av of (9)).

    python studies/mechanism/c0_knobs.py [knob ...]        # resumable: finished runs are skipped
"""
import csv
import json
import math
import sys
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from refsim.channel import set_flow_profile
from refsim.runner import run_method
from refsim.scene import Scene
from refsim.state import FLUID
from refsim_sph.method import SPHMethod
from refsim_sph.equilibrate import equilibrate
from refsim_sph.params import rho0_for_pressure

HERE = Path(__file__).parent
OUT = HERE / "runs"
FORCES = (2e-6, 6.32456e-6)
N, T_END = 1600, 2000.0


class Knob(SPHMethod):
    """The SPH method with one piece changed (``knob``); the same in every other respect."""

    def __init__(self, knob):
        self.knob = knob

    def parameters(self, scene):
        par = SPHMethod.parameters(scene)
        if self.knob == "core_off":
            par = replace(par, f_core=0.0)
        elif self.knob == "p_run":
            par = replace(par, p_run=0.01 * par.K)
        elif self.knob in ("soft", "stiff"):
            s = 0.5 if self.knob == "soft" else 2.0
            par = replace(par, B=s * par.B, K=s * par.K, v_s=math.sqrt(s) * par.v_s, p_target=s * par.p_target,
                          p_run=s * par.p_run)
        return par

    def build(self, scene, rng):
        sim = super().build(scene, rng)
        if self.knob == "disorder":
            # jitter, then the suspension's equilibration (section 4: compress, release to 0.01 K,
            # hold, damped) relaxes the glass before the run's pressure and the profile (9) are set
            st, sph, par = sim.state, sim.forces[0], self.parameters(scene)
            fl = np.nonzero(st.kind == FLUID)[0]
            st.x[fl] += rng.uniform(-0.25, 0.25, (len(fl), 2)) * par.a
            lo, hi = sim.y_bounds if sim.y_bounds is not None else (st.x[fl, 1].min(), st.x[fl, 1].max())
            st.x[fl, 1] = st.x[fl, 1].clip(lo + 0.1 * par.a, hi - 0.1 * par.a)
            sim.box.wrap(st.x)
            ch = SimpleNamespace(state=st, bodies=None, box=sim.box, y_bounds=sim.y_bounds,
                                 w=sim.info.channel_width)
            self.eq = equilibrate(ch, sim.forces, par, sim.dt)
            sim.refresh_masks()                    # drops the neighbour list: rebuilt at the new sites
            sim.compute_forces()
            rho = sph.rho[st.kind == FLUID]
            sph.rho0 = rho0_for_pressure(rho, par.B, par.gamma, par.p_run)
            sph.nu = par.mu0 / float(np.mean(rho))
            set_flow_profile(ch, self.v_max(scene, par, ch.w), 1.0)
            sim.needs_forces = True
        return sim


def run(knob, g):
    out = OUT / f"{knob}_g{g:g}"
    if (out / "result.json").exists():
        return out
    scene = Scene(method="sph", concentration=0.0, n_particles=N, seed=0, time=T_END, body_force=g,
                  dt_factor=0.02 if knob == "dt_paper" else None)
    run_method(Knob(knob), scene, out=out, progress=lambda r: print(f"{knob} g={g:g}: {r.progress_text()}", flush=True))
    return out


def main(knobs):
    rows = []
    for knob in knobs:
        for g in FORCES:
            out = run(knob, g)
            z = np.load(out / "arrays.npz")
            t, v = z["time"], z["com_velocity"]
            keep = np.unique(np.searchsorted(t, np.arange(0.0, T_END + 1, 50.0)).clip(0, len(t) - 1))
            rows += [dict(knob=knob, f_p=g, time=float(t[k]), v_com_over_start=float(v[k] / v[0])) for k in keep]
            print(f"{knob:9s} f_p = {g:.3g}: v_com(t = {t[-1]:.0f}) / start = {v[-1] / v[0]:.3f}")
    path = HERE / "c0_knobs.csv"
    old = [r for r in csv.DictReader(open(path))] if path.exists() else []
    old = [r for r in old if r["knob"] not in knobs]
    with open(path, "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=["knob", "f_p", "time", "v_com_over_start"])
        wr.writeheader()
        wr.writerows(old + rows)
    json.dump({"code": sys.argv[0]}, open(OUT / "INFO.json", "w"))


if __name__ == "__main__":
    main(sys.argv[1:] or ["base", "core_off", "p_run", "dt_paper", "disorder", "soft", "stiff"])
