"""Issue 28: do the particle method's disks move as Stokes flow of the same disks would move them?

For a run that kept frames (``--snapshots-every``), take its disks at a few late frames, solve steady
Stokes flow of that very layout with the oracle (free disks, the run's density ratio), and compare
disk by disk: the angular velocities Omega and the velocities along the flow U (the run's U and Omega
from the displacement and the turn between the two frames around it), both scaled to the run's driving (the oracle has
mu_f = rho_f = g = 1; the run's velocities are divided by g rho_f / mu_f).  Slopes of run against
Stokes near 1 mean the disks are carried as in Stokes flow; below 1, they are held back.

    python studies/mechanism/disk_motion.py RUN_DIR [RUN_DIR ...]   # prints a table, writes disk_motion.json
"""
import json
import sys
from pathlib import Path

import numpy as np

from refsim import oracle
from refsim.animate import carrier_viscosity, load_frames

HERE = Path(__file__).parent
CELLS_PER_RADIUS = 16


def slope(x, y):
    """Least-squares slope of y = s x through the origin, and its standard error."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    s = float(x @ y / (x @ x))
    r = y - s * x
    se = float(np.sqrt(r @ r / max(len(x) - 1, 1) / (x @ x)))
    return s, se


def compare(folder, frames_back=(6, 4, 2)):
    res, fr = load_frames(folder)
    mu_f = carrier_viscosity(res)
    x0, x1, _, w = (float(v) for v in fr["extent"])
    L = x1 - x0
    R = float(np.asarray(res.series["proppant_radius"])[0])
    scale = res.body_force / mu_f            # rho_f = 1 (the fluid's nominal density)
    rows = []
    for back in frames_back:
        k = len(fr["time"]) - 1 - back
        xy = fr["disk_xy"][k].astype(float)
        lay = oracle.Layout(np.c_[np.mod(xy[:, 0], L), xy[:, 1].clip(R, w - R)], R, w, L,
                            res.scene.get("density_ratio", 2.0), overlaps_allowed=True)
        flow = oracle.solve(lay, CELLS_PER_RADIUS)
        dt = float(fr["time"][k + 1] - fr["time"][k - 1])
        dx = fr["disk_xy"][k + 1, :, 0].astype(float) - fr["disk_xy"][k - 1, :, 0].astype(float)
        dx = np.mod(dx + 0.5 * L, L) - 0.5 * L          # a disk that crossed the periodic edge
        u_run = dx / dt / scale
        # the rotation over the two frame intervals around k (a thermal disk's instantaneous Omega is
        # mostly Brownian; its turn over ~2 x snapshots_every steps is the drift the flow gives it)
        dth = fr["disk_angle"][k + 1].astype(float) - fr["disk_angle"][k - 1].astype(float)
        dth = np.mod(dth + np.pi, 2 * np.pi) - np.pi
        om_run = dth / dt / scale
        s_om, e_om = slope(flow.omega, om_run)
        s_u, e_u = slope(flow.U[:, 0], u_run)
        rows.append(dict(time=float(fr["time"][k]), omega_slope=s_om, omega_slope_se=e_om, u_slope=s_u,
                         u_slope_se=e_u, v_av_run=float(fr["com_velocity"][k]) / scale, v_av_stokes=float(flow.v_av)))
        print(f"{Path(folder).name} t = {rows[-1]['time']:.0f}: Omega run/Stokes {s_om:.3f} +- {e_om:.3f}, "
              f"U run/Stokes {s_u:.3f} +- {e_u:.3f}, v_com run/Stokes {rows[-1]['v_av_run'] / flow.v_av:.3f}",
              flush=True)
    return dict(run=str(folder), method=res.method, n_particles=res.n_particles, concentration=res.concentration,
                seed=res.seed, rows=rows)


if __name__ == "__main__":
    out = HERE / "disk_motion.json"
    done = json.loads(out.read_text()) if out.exists() else {}
    for folder in sys.argv[1:]:
        done[Path(folder).name] = compare(folder)
        out.write_text(json.dumps(done, indent=1))
