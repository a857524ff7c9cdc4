"""The Berendsen stripe thermostat of section 3.1, eq. (16).

Core physics, not one method's: any particle method whose fluid particles carry heat into a stripe
can take it out there (the ``pd`` method does; a plugin imports it from here,
``from refsim.thermostat import StripeBerendsen``).  Registered by the core
(:mod:`refsim.builtin`) under the name ``berendsen-stripe``.
"""
from __future__ import annotations

import numpy as np

from .interfaces import Thermostat
from .state import FLUID


def stream_velocity(y, v, m, y_lo, layer, n_layers):
    """Mass-weighted mean velocity of each layer ``[y_lo + k layer, y_lo + (k+1) layer)``.

    Returns ``(k, u)``: the layer index of every particle and the (n_layers, 2) stream
    velocities (zero for empty layers).  Vectorized with ``np.bincount``.
    """
    k = np.clip(((y - y_lo) / layer).astype(np.intp), 0, n_layers - 1)
    mass = np.bincount(k, m, n_layers)
    px = np.bincount(k, m * v[:, 0], n_layers)
    py = np.bincount(k, m * v[:, 1], n_layers)
    inv = np.divide(1.0, mass, out=np.zeros(n_layers), where=mass > 0)
    return k, np.column_stack([px * inv, py * inv])


class StripeBerendsen(Thermostat):
    """Berendsen velocity rescaling of the thermal velocities in a stripe, eq. (16).

    Every step the fluid particles with ``0 <= x < width`` (the stripe at the left of the box,
    where fluid enters after crossing the periodic boundary) are binned in layers of width
    ``layer`` (a_cut) across the channel; the stream velocity of a layer is the mass-weighted
    mean velocity of its stripe particles.  The thermal velocities ``v_i - v(r_i)`` are scaled by

        k = sqrt(K0 / K_a),  K_a = 1/2 sum_i m_i (v_i - v(r_i))^2,                   (16)

    or, with a relaxation time ``tau``, by the Berendsen factor
    ``k = sqrt(1 + dt/tau (K0/K_a - 1))`` (``tau = dt`` is (16)).  ``K0 = n_stripe kT``:
    in 2D a particle has two quadratic degrees of freedom.  The layer momenta are unchanged
    (the thermal velocities of a layer sum to zero), so the stripe exchanges no momentum with
    the flow.

    With ``dof_correction`` the target is ``(n_stripe - n_layers_occupied) kT``, the mean of
    K_a in equilibrium at kT (each layer mean takes two degrees of freedom); without it (the
    paper's form, the default) the stripe settles ~1/n_per_layer hotter than kT
    (about 9 % with 11 particles per layer for the PD channel).

    .. warning::
       The Berendsen thermostat does not sample the canonical ensemble: it suppresses the
       fluctuations of the kinetic energy (with ``tau = dt`` they are removed entirely in the
       stripe).  It is used here, as in the paper, only to extract the heat produced by the
       shear flow; equilibrium fluctuation properties measured in the stripe are not canonical.

    Parameters
    ----------
    kT : float
        Target temperature (energy units; kT = 1.5 D for PD).
    width : float
        Stripe width along x (5 a).
    layer : float
        Layer width across the channel (a_cut).
    y_lo, y_hi : float
        Extent binned into layers (the channel, 0 .. w).
    dt, tau : float, optional
        Time step and relaxation time; ``tau=None`` (default) means ``tau = dt``, eq. (16).
    dof_correction : bool
        Subtract the degrees of freedom taken by the layer means from K0.
    """

    name = "berendsen-stripe"
    touches_bodies = False        # fluid particles only (members and disks are never rescaled)
    #: from the scene, not state: a checkpoint may not change them (refsim.checkpoint)
    checkpoint_derived = ("kT", "width", "layer", "y_lo", "n_layers", "c", "dof_correction")

    def __init__(self, kT: float, width: float, layer: float, y_lo: float, y_hi: float,
                 dt: float | None = None, tau: float | None = None, dof_correction: bool = False):
        if not (kT > 0 and width > 0 and layer > 0 and y_hi > y_lo):
            raise ValueError(f"stripe thermostat needs kT, width, layer > 0 and y_hi > y_lo, got "
                             f"{kT}, {width}, {layer}, {y_lo}, {y_hi}")
        if tau is not None and not (dt is not None and tau >= dt > 0):
            raise ValueError(f"Berendsen relaxation time tau must be >= dt > 0, got tau={tau}, dt={dt}")
        self.kT, self.width, self.layer = float(kT), float(width), float(layer)
        self.y_lo, self.n_layers = float(y_lo), max(1, int(np.ceil((y_hi - y_lo) / layer)))
        self.c = 1.0 if tau is None else dt / tau
        self.dof_correction = bool(dof_correction)
        self._fluid = None

    @classmethod
    def example(cls, sim):
        """A stripe thermostat on ``sim`` (PD parameters from ``sim.info`` if present, else a stripe
        of a fifth of the box at the current mean kinetic energy per free particle)."""
        p, box = getattr(sim.info, "parameters", None) or {}, sim.box
        n = max(int(np.count_nonzero(sim.state.free)), 1)
        kT = p.get("kT") or sim.kinetic_energy() / n or 1.0
        return cls(kT=kT, width=p.get("stripe", 0.2 * box.lx), layer=p.get("a_cut", box.ly / 10),
                   y_lo=box.y_lo, y_hi=box.y_hi, dt=sim.dt)

    def _stripe(self, sim):
        """Indices of the fluid particles now in the stripe 0 <= x < width."""
        st = sim.state
        if self._fluid is None or self._fluid[0] is not st:
            self._fluid = (st, np.nonzero((st.kind == FLUID) & st.free)[0])
        fl = self._fluid[1]
        return fl[st.x[fl, 0] < self.width]

    def _measure(self, sim):
        """Stripe particles, their layers, the layer stream velocities, thermal velocities and K_a."""
        st = sim.state
        sel = self._stripe(sim)
        m = st.m[sel]
        k, u = stream_velocity(st.x[sel, 1], st.v[sel], m, self.y_lo, self.layer, self.n_layers)
        dv = st.v[sel] - u[k]
        return sel, k, u, dv, 0.5 * float(np.sum(m * np.einsum("ij,ij->i", dv, dv)))

    def _target(self, sel, k) -> float:
        n = len(sel)
        if self.dof_correction:
            n -= np.count_nonzero(np.bincount(k, minlength=self.n_layers))
        return n * self.kT

    def k0(self, sim) -> float:
        """K0 of (16) for the particles now in the stripe: n_stripe kT (minus occupied layers with
        dof_correction)."""
        sel, k, *_ = self._measure(sim)
        return self._target(sel, k)

    def thermal_energy(self, sim) -> float:
        """K_a of (16) for the particles now in the stripe."""
        return self._measure(sim)[-1]

    def target(self, sim) -> float:
        """Aimed thermal kinetic energy per stripe particle, K0 / n_stripe (kT without dof_correction).

        Per particle (like :meth:`measure`) so that the verification kit can average it over steps
        while particles enter and leave the stripe."""
        sel, k, *_ = self._measure(sim)
        return self._target(sel, k) / max(len(sel), 1)

    def measure(self, sim) -> float:
        """Current thermal kinetic energy per stripe particle, K_a / n_stripe."""
        sel, *_, Ka = self._measure(sim)
        return Ka / max(len(sel), 1)

    def apply(self, sim) -> None:
        sel, k, u, dv, Ka = self._measure(sim)
        if no_thermal_motion(Ka, sim.state.m[sel], sim.state.v[sel]):
            return
        lam = np.sqrt(max(1.0 + self.c * (self._target(sel, k) / Ka - 1.0), 0.0))
        sim.state.v[sel] = u[k] + lam * dv


#: a K_a below this fraction of the stripe's kinetic energy is round-off of the stream velocity, not
#: thermal motion (a one-particle layer's (m v) / m is an ulp off v: K_a ~ 1e-31 of it, and the
#: factor sqrt(K0 / K_a) ~ 1e15 would blow that up to kT)
ROUND_OFF = 1e-20


def no_thermal_motion(K_a: float, m, v) -> bool:
    """True when K_a of (16) is zero up to round-off (:data:`ROUND_OFF`): nothing to scale."""
    v = np.asarray(v, dtype=float)
    kinetic = 0.5 * float(np.sum(np.asarray(m, dtype=float) * np.einsum("ij,ij->i", v, v))) if len(v) else 0.0
    return K_a <= ROUND_OFF * kinetic or K_a <= 0.0


def stripe_berendsen_plain(x, v, m, is_fluid, kT, width, layer, y_lo, n_layers, c=1.0):
    """Readable loop version of :meth:`StripeBerendsen.apply` (teaching reference); returns new velocities."""
    v = np.array(v, dtype=float)
    inside = [i for i in range(len(x)) if is_fluid[i] and x[i][0] < width]
    layers = {}
    for i in inside:
        k = min(max(int((x[i][1] - y_lo) / layer), 0), n_layers - 1)
        layers.setdefault(k, []).append(i)
    stream = {}
    for k, members in layers.items():
        mass = sum(m[i] for i in members)
        stream[k] = sum(m[i] * v[i] for i in members) / mass
    K_a = 0.0
    for k, members in layers.items():
        for i in members:
            K_a += 0.5 * m[i] * float(np.dot(v[i] - stream[k], v[i] - stream[k]))
    if no_thermal_motion(K_a, [m[i] for i in inside], [v[i] for i in inside]):
        return v
    lam = np.sqrt(max(1.0 + c * (len(inside) * kT / K_a - 1.0), 0.0))
    for k, members in layers.items():
        for i in members:
            v[i] = stream[k] + lam * (v[i] - stream[k])
    return v
