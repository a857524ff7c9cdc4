"""The paper's figures 2-7 as PNG files (matplotlib object API on the Agg canvas: no screen, no pyplot state).

Each function takes plain numbers (what the CSV beside the figure holds), draws one figure and
writes it atomically.  Captions say what the error bars are.
"""
from __future__ import annotations

import io
import textwrap

import numpy as np

from .storage import atomic_write_bytes



def _figure(ncols, nrows=1, size=(4.6, 3.8)):
    from matplotlib.figure import Figure
    fig = Figure(figsize=(size[0] * ncols, size[1] * nrows), layout="constrained")
    return fig, fig.subplots(nrows, ncols, squeeze=False).ravel()


def save(fig, path, caption=None) -> None:
    """Write ``fig`` as PNG to ``path`` atomically, with ``caption`` as its title line."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    if caption:
        fig.suptitle(textwrap.fill(caption, int(fig.get_figwidth() * 14)), fontsize=9)
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130)
    atomic_write_bytes(path, buf.getvalue())


def com_velocity(panels, path, caption=None) -> None:
    """Figure 4: centre-of-mass velocity against time.

    ``panels``: list of ``(title, [(label, t, v, t_steady, v_av), ...])``, one panel per method;
    the steady-state mean ``v_av`` is drawn dotted from ``t_steady`` on.
    """
    fig, axes = _figure(len(panels))
    for ax, (title, lines) in zip(axes, panels):
        for k, (label, t, v, t_steady, v_av) in enumerate(lines):
            ax.plot(t, v, lw=0.8, color=f"C{k}", label=label)
            if len(t) and np.isfinite(v_av):
                ax.plot([t_steady, t[-1]], [v_av, v_av], ":", color=f"C{k}", lw=1.5)
        if not lines:
            ax.text(0.5, 0.5, "no time series\n(closed-form method)", ha="center", transform=ax.transAxes)
        ax.set(title=title, xlabel="time t", ylabel="centre-of-mass velocity $v_x$")
        ax.legend(fontsize=8) if lines else None
    save(fig, path, caption)


def profiles(panels, path, caption=None) -> None:
    """Figure 5: time-averaged velocity profiles with dashed parabolas of the same maximum.

    ``panels``: list of ``(title, [(label, y, v, v_err, y_parabola, v_parabola), ...])``.
    """
    fig, axes = _figure(len(panels))
    for ax, (title, lines) in zip(axes, panels):
        for k, (label, y, v, err, yp, vp) in enumerate(lines):
            color = f"C{k}"
            ax.errorbar(y, v, yerr=err, fmt="o", ms=3, color=color, capsize=2, label=label)
            ax.plot(yp, vp, "--", color=color, lw=1)
        ax.set(title=title, xlabel="position across the channel y / w", ylabel="velocity $v_x$")
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=8)
    save(fig, path, caption)


def relative_viscosity(panels, path, caption=None, einstein=True, fit34=True, band=None) -> None:
    """Figures 6 and 7: mu_s(c)/mu_s(0) against c, with the 2D Einstein line (1) and the fit (34).

    ``panels``: list of ``(title, [(label, c, mu_rel, err, marker, color), ...])``; ``err`` may be None.
    ``band``: ``(label, c, mu_rel, err)`` drawn on every panel as a line with a shaded +- 2 err (the
    Stokes oracle's mean over layouts, :func:`refsim.oracle.band`).
    """
    from .theory import einstein as _einstein, fit34 as _fit34
    fig, axes = _figure(len(panels))
    for ax, (title, series) in zip(axes, panels):
        cmax = max([0.3] + [float(np.nanmax(s[1])) for s in series if len(s[1])])
        c = np.linspace(0, cmax, 100)
        if einstein:
            ax.plot(c, _einstein(c, dim=2), "k-", lw=1, label="Einstein 2D (1): 1 + 2c")
        if fit34:
            ax.plot(c, _fit34(c), "k--", lw=1, label="fit (34): 1 + 2c + 28.5 c$^3$")
        if band is not None:
            blabel, bc, bmu, berr = band
            bc, bmu, berr = (np.asarray(v, float) for v in (bc, bmu, berr))
            ax.plot(bc, bmu, "-", color="0.45", lw=1.2, label=blabel)
            ax.fill_between(bc, bmu - 2 * berr, bmu + 2 * berr, color="0.6", alpha=0.35, lw=0)
        for label, cc, mu, err, marker, color in series:
            ax.errorbar(cc, mu, yerr=err, fmt=marker, ms=5, capsize=3, color=color, mfc="none", label=label)
        ax.set(title=title, xlabel="proppant concentration c", ylabel=r"$\mu_s(c)/\mu_s(0)$")
        ax.legend(fontsize=7)
    save(fig, path, caption)


def resolution(panels, path, caption=None) -> None:
    """Figure 7 as a resolution study: mu_rel against a/R (R/a on the top axis) at fixed c, with
    the fit (34) and the 2D Einstein line (1) at that c, and each method's extrapolation to
    a/R -> 0 (:func:`refsim.analysis.fit_resolution`) with its confidence interval.

    ``panels``: list of ``(c, [(label, r_over_a, mu, std, color, fit_or_None), ...])``.
    """
    from .theory import einstein as _einstein, fit34 as _fit34
    fig, axes = _figure(len(panels), size=(5.0, 4.0))
    for ax, (c, series) in zip(axes, panels):
        ax.axhline(float(_fit34(c)), color="k", ls="--", lw=1, label=f"fit (34): {float(_fit34(c)):.3f}")
        ax.axhline(float(_einstein(c, dim=2)), color="k", ls=":", lw=1,
                   label=f"Einstein 2D (1): {float(_einstein(c, dim=2)):.3f}")
        xmax = 0.55
        lo, hi = [float(_fit34(c)), float(_einstein(c, dim=2))], [float(_fit34(c))]
        for k, (label, ra, mu, std, color, fit) in enumerate(series):
            e = nan_to_zero(std)
            lo += list(np.asarray(mu) - e) + ([fit.mu_inf] if fit is not None else [])
            hi += list(np.asarray(mu) + e) + ([fit.mu_inf] if fit is not None else [])
            x = 1.0 / np.asarray(ra, float)
            xmax = max(xmax, float(np.max(x)) * 1.08 if len(x) else xmax)
            ax.errorbar(x, mu, yerr=nan_to_zero(std), fmt="osD"[k % 3], ms=5, capsize=3, color=color, mfc="none",
                        label=label)
            if fit is not None:
                xx = np.linspace(0.0, float(np.max(x)), 50)
                ax.plot(xx, fit.mu_inf + fit.b * xx, "-", color=color, lw=0.8, alpha=0.7)
                ax.errorbar([0.0], [fit.mu_inf], yerr=[[fit.mu_inf - fit.ci[0]], [fit.ci[1] - fit.mu_inf]],
                            fmt="*", ms=9, capsize=4, color=color,
                            label=f"{label.split(',')[0]} at a/R -> 0: {fit.mu_inf:.3f} "
                                  f"[{fit.ci[0]:.3f}, {fit.ci[1]:.3f}]")
        span = max(hi) - min(lo)
        # the axis shows the data and the extrapolated values; a wider interval runs off it (legend)
        ax.set(title=f"c = {c:g}", xlabel="a / R (lattice spacing / disk radius)",
               ylabel=r"$\mu_s(c)/\mu_s(0)$", xlim=(-0.02, xmax),
               ylim=(min(lo) - 0.15 * span, max(hi) + 0.35 * span))
        top = ax.secondary_xaxis("top", functions=(lambda v: 1.0 / np.maximum(v, 1e-9),
                                                    lambda v: 1.0 / np.maximum(v, 1e-9)))
        top.set_xticks([2, 3, 4, 5, 7, 10, 14])
        top.set_xlabel("R / a")
        ax.legend(fontsize=7)
    save(fig, path, caption)


def power_law(profiles, fluxes, path, caption=None) -> None:
    """Power-law carrier: v/v_m against y/w (markers) with (9) (lines); ln v_av against ln f_p with
    (10) and the fit of (13).  ``profiles``: ``[(n, y/w, v/v_m, exact/v_m)]``; ``fluxes``:
    ``[(n, f_p, v_av, exact, fit_or_None)]``."""
    fig, (a1, a2) = _figure(2)
    for k, (n, y, v, e) in enumerate(profiles):
        col = f"C{k}"
        a1.plot(y, v, "o", ms=3, color=col, mfc="none", label=f"SPH, n = {n:g}")
        a1.plot(y, e, "-", lw=1, color=col)
    a1.set(xlabel="y / w", ylabel="v / v_m of (9)", title="profiles; lines: (9)")
    a1.legend(fontsize=7)
    for k, (n, f, v, e, fit) in enumerate(fluxes):
        col = f"C{k}"
        a2.plot(np.log(f), np.log(v), "o", color=col, mfc="none",
                label=f"n = {n:g}" + (f": fit n = {fit.n:.4f} +- {fit.n_err:.4f}" if fit is not None else ""))
        a2.plot(np.log(f), np.log(e), "-", lw=1, color=col)
        if fit is not None:
            a2.plot(np.log(f), fit.C + fit.A * np.log(f), ":", lw=1, color="k")
    a2.set(xlabel="ln f_p", ylabel="ln v_av", title="(13): lines (10), dotted: fit")
    a2.legend(fontsize=7)
    save(fig, path, caption)


def rheology(series, path, caption=None) -> None:
    """Suspension rheology from (13): behaviour index n and the relative viscosity at the carrier's wall
    shear rate against c, each point the mean over seeds with its interval; n = 1 (Newtonian) and, for
    the viscosity, the fit (34) and the 2D Einstein line (1).  ``series``: ``[(label, c, n, (n_lo, n_hi),
    mu_rel, (lo, hi), colour, marker)]`` with the interval bounds as arrays."""
    from .theory import einstein as _einstein, fit34 as _fit34
    fig, (a1, a2) = _figure(2, size=(5.2, 4.0))
    cmax = max([0.5] + [float(np.max(s[1])) for s in series if len(s[1])])
    a1.axhline(1.0, color="k", lw=1, label="n = 1 (Newtonian)")
    c = np.linspace(0, cmax, 100)
    a2.plot(c, _einstein(c, dim=2), "k-", lw=1, label="Einstein 2D (1)")
    a2.plot(c, _fit34(c), "k--", lw=1, label="fit (34)")
    for label, cc, n, (nlo, nhi), m, (mlo, mhi), col, mk in series:
        cc, n, m = (np.asarray(x, float) for x in (cc, n, m))
        a1.errorbar(cc, n, yerr=[n - np.asarray(nlo), np.asarray(nhi) - n], fmt=mk, ms=5, capsize=3, color=col,
                    mfc="none", label=label)
        a2.errorbar(cc, m, yerr=[m - np.asarray(mlo), np.asarray(mhi) - m], fmt=mk, ms=5, capsize=3, color=col,
                    mfc="none", label=label)
    lo = min([0.8] + [float(np.min(s[3][0])) for s in series if len(s[1])])
    hi = max([1.2] + [float(np.max(s[3][1])) for s in series if len(s[1])])
    a1.set(xlabel="proppant concentration c", ylabel="behaviour index n of (13)",
           title="n(c): seed-by-seed fits, 95 % interval over seeds", ylim=(max(lo, 0.0) - 0.05, min(hi, 2.5) + 0.05))
    a2.set(xlabel="proppant concentration c", ylabel=r"$\mu_s / \mu_f$ at the carrier's wall shear rate",
           title=r"$M_s \dot\gamma^{n_s - 1} / M_f \dot\gamma^{n_f - 1}$ (13), 95 % interval")
    a1.legend(fontsize=7)
    a2.legend(fontsize=7)
    save(fig, path, caption)


def nan_to_zero(x):
    """Error bars with NaN (one seed) drawn as none."""
    x = np.asarray(x, float)
    return np.where(np.isfinite(x), x, 0.0)


def snapshots(panels, path, caption=None) -> None:
    """Figures 2 and 3: particle positions, fluid vs proppant members (and walls).

    ``panels``: list of ``(title, x, kind, w)`` with ``x`` of shape (N, 2) and ``kind`` the
    :mod:`refsim.state` kinds.
    """
    from .state import FLUID, PROPPANT, WALL
    ncols = min(len(panels), 2)
    nrows = -(-len(panels) // ncols)
    fig, axes = _figure(ncols, nrows, size=(4.2, 4.4))
    for ax, (title, x, kind, w) in zip(axes, panels):
        side = np.sqrt(max(np.count_nonzero(kind != PROPPANT), 1))
        s = (0.8 * 72 * 3.6 / side) ** 2
        for k, color, label in ((FLUID, "#9ecae1", "fluid"), (WALL, "0.35", "wall"),
                                (PROPPANT, "#a50f15", "proppant")):
            sel = kind == k
            ax.scatter(x[sel, 0], x[sel, 1], s=s, c=color, lw=0, label=label)
        ax.set(title=title, aspect="equal", xlim=(0, w))
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in axes[len(panels):]:
        ax.set_axis_off()
    axes[0].legend(fontsize=7, loc="upper right", markerscale=2)
    save(fig, path, caption)


def run_summary(res, path) -> None:
    """The picture of one run (``refsim run`` writes it as ``DIR/run.png``; ``refsim plot DIR``).

    ``res`` is a :class:`refsim.Result` (with its ``series``).  Panels: the time-averaged profile
    against the Poiseuille parabola (9) of the measured mu_eff (the parabola of the same v_av, no
    free parameter), and its residual with the layers' standard errors; the centre-of-mass velocity
    against time with the steady window (what v_av averages) shaded and v_av +- its standard error;
    with proppant the disks at the end of the run, otherwise the key numbers.
    """
    from matplotlib.patches import Circle, Rectangle
    fig, axes = _figure(2, 2, size=(4.8, 3.6))
    a_prof, a_res, a_com, a_last = axes
    w, f_p, mu = float(res.channel_width), float(res.f_p), float(res.mu_eff)
    y = np.asarray(res.profile.get("y", []), float)
    v = np.asarray(res.profile.get("v", []), float)
    err = nan_to_zero(res.profile.get("v_stderr", np.zeros(len(y))))
    yy = np.linspace(0.0, w, 200)
    ok = np.isfinite(mu) and mu > 0 and len(y) > 0
    poiseuille = (lambda q: f_p / (2.0 * mu) * q * (w - q)) if ok else (lambda q: np.full_like(q, np.nan))
    if len(y):
        a_prof.errorbar(y / w, v, yerr=err, fmt="o", ms=3, capsize=2, color="C0", label="measured (layers)")
    a_prof.plot(yy / w, poiseuille(yy), "k--", lw=1, label=r"(9) with $\mu_{eff}$ (same $v_{av}$)")
    a_prof.set(xlabel="y / w", ylabel="velocity $v_x$", title="time-averaged profile")
    a_prof.set_ylim(bottom=0)
    a_prof.legend(fontsize=7, loc="lower center")
    if len(y):
        a_res.errorbar(y / w, v - poiseuille(y), yerr=err, fmt="o", ms=3, capsize=2, color="C0")
    a_res.axhline(0.0, color="k", lw=0.8)
    a_res.set(xlabel="y / w", ylabel="profile - (9)",
              title=f"residual (parabola deviation {float(res.parabola_deviation):.3g})")
    t = np.asarray(res.series.get("time", []), float)
    vc = np.asarray(res.series.get("com_velocity", []), float)
    if len(t):
        step = max(1, len(t) // 20000)           # enough points for the eye, a cheap PNG
        a_com.plot(t[::step], vc[::step], lw=0.6, color="C0", label="centre-of-mass velocity")
        t0, t1 = float(res.steady_from_time), float(t[-1])
        a_com.axvspan(t0, t1, color="C1", alpha=0.15, lw=0, label="steady window (averaged)")
        if np.isfinite(res.v_av):
            a_com.plot([t0, t1], [res.v_av, res.v_av], "-", color="C1", lw=1.5,
                       label=f"v_av = {res.v_av:.4g} ± {res.v_av_stderr:.2g}")
        a_com.legend(fontsize=7)
    else:
        a_com.text(0.5, 0.5, "no time series\n(closed-form method)", ha="center", va="center",
                   transform=a_com.transAxes)
    a_com.set(xlabel="time t", ylabel="$v_x$ of the centre of mass", title="v(t) and the steady window")
    xy = np.asarray(res.series.get("proppant_xy", np.zeros((0, 2))), float).reshape(-1, 2)
    radius = np.broadcast_to(np.asarray(res.series.get("proppant_radius", 0.0), float), (len(xy),))
    if len(xy):
        a_last.add_patch(Rectangle((0, 0), w, w, fill=False, lw=1, ec="0.3"))
        for (cx, cy), r in zip(xy, radius):
            for dx in (-w, 0.0, w):                 # periodic along x: draw the images that show
                if -r < cx + dx < w + r:
                    a_last.add_patch(Circle((cx + dx, cy), r, color="#a50f15", alpha=0.8, lw=0))
        a_last.set(xlim=(0, w), ylim=(-0.03 * w, 1.03 * w), aspect="equal", xlabel="x (flow)", ylabel="y",
                   title=f"{len(xy)} disks at t = {float(res.time):.4g} (c = {float(res.concentration):.3g})")
    else:
        a_last.set_axis_off()
        rows = [("method", res.method), ("c placed", f"{float(res.concentration):.4g}"),
                ("N", res.n_particles), ("steps", f"{res.steps} of dt = {float(res.dt):.4g}"),
                ("v_av", f"{res.v_av:.6g} ± {res.v_av_stderr:.2g}"),
                ("mu_eff (12)", f"{res.mu_eff:.6g} ± {res.mu_eff_stderr:.2g}"),
                ("w", f"{w:.4g}"), ("stopped", textwrap.fill(str(res.stopped_because), 40))]
        a_last.text(0.02, 0.98, "\n".join(f"{k}: {val}" for k, val in rows), va="top", ha="left",
                    fontsize=8, family="monospace", transform=a_last.transAxes)
    caption = (f"{res.method}, c = {float(res.concentration):.3g} ({res.n_proppant} disks), "
               f"N = {res.n_particles}, seed {res.seed}: v_av = {res.v_av:.5g} ± {res.v_av_stderr:.2g}, "
               f"mu_eff = {res.mu_eff:.5g} ± {res.mu_eff_stderr:.2g}; {res.stopped_because}")
    save(fig, path, caption)
