"""The stripe Berendsen thermostat (refsim.thermostat, section 3.1, eq. 16): the readable loop
``stripe_berendsen_plain`` against the vectorised ``StripeBerendsen.apply``.

Contracts: the two give the same velocities to 1e-12 on random stripes (kinds, masses, layers,
particles beyond the binned extent, any relaxation factor dt/tau); the loop scales every stripe
particle's thermal velocity v_i - v(r_i) by the one Berendsen factor
k = sqrt(1 + dt/tau (n_stripe kT / K_a - 1)) (k = sqrt(K0 / K_a) for tau = dt, eq. 16), so K_a
becomes K_a + dt/tau (K0 - K_a) and the layer momenta are unchanged; nothing outside the stripe moves.
"""
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from refsim.state import FLUID, PROPPANT, WALL, ParticleState
from refsim.thermostat import StripeBerendsen, stripe_berendsen_plain


def random_stripe(seed, n, tau_steps):
    rng = np.random.default_rng(seed)
    y_lo, w = rng.uniform(-2, 2), rng.uniform(3, 10)
    layer, width = rng.uniform(0.3, 2.0), rng.uniform(0.5, 4.0)
    x = np.column_stack([rng.uniform(0, 6, n), rng.uniform(y_lo - 0.5, y_lo + w + 0.5, n)])
    kind = rng.choice([FLUID, FLUID, FLUID, WALL, PROPPANT], n)
    fixed = (kind == WALL) | (rng.uniform(size=n) < 0.1)            # some fixed fluid too
    state = ParticleState(x=x, v=rng.normal(rng.uniform(-1, 1, 2), rng.uniform(0.1, 3), (n, 2)),
                          m=rng.uniform(0.5, 2.0, n), kind=kind, fixed=fixed)
    dt = 0.01
    th = StripeBerendsen(kT=rng.uniform(0.1, 3), width=width, layer=layer, y_lo=y_lo, y_hi=y_lo + w, dt=dt,
                         tau=None if tau_steps is None else tau_steps * dt)
    return state, th


def plain(state, th):
    return stripe_berendsen_plain(state.x, state.v, state.m, (state.kind == FLUID) & state.free, th.kT, th.width,
                                  th.layer, th.y_lo, th.n_layers, th.c)


@pytest.mark.property
@settings(max_examples=60)
@given(st.integers(0, 2 ** 32 - 1), st.integers(0, 80), st.sampled_from([None, 1.0, 3.0, 40.0]))
def test_plain_loop_equals_the_fast_thermostat(seed, n, tau_steps):
    state, th = random_stripe(seed, n, tau_steps)
    sim = SimpleNamespace(state=state)
    stripe = th._stripe(sim)
    kinetic = 0.5 * np.sum(state.m[stripe, None] * state.v[stripe] ** 2)
    assume(th.thermal_energy(sim) > 1e-9 * kinetic)     # thermal motion above round-off (see the xfail below)
    expected = plain(state, th)
    v_before = state.v.copy()
    th.apply(sim)
    scale = 1.0 + np.abs(v_before).max(initial=0.0)
    assert np.abs(state.v - expected).max(initial=0.0) <= 1e-12 * scale


def _thermal(state, sel, layer_of, n_layers):
    m, v = state.m[sel], state.v[sel]
    mass = np.bincount(layer_of, m, n_layers)
    u = np.column_stack([np.bincount(layer_of, m * v[:, d], n_layers) for d in (0, 1)])
    u = np.divide(u, mass[:, None], out=np.zeros_like(u), where=mass[:, None] > 0)
    dv = v - u[layer_of]
    return dv, 0.5 * float(np.sum(m[:, None] * dv * dv)), mass[:, None] * u


@pytest.mark.parametrize("tau_steps", [None, 4.0])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_plain_loop_scales_thermal_velocities_by_the_berendsen_factor(seed, tau_steps):
    state, th = random_stripe(seed, 400, tau_steps)
    stripe = np.nonzero((state.kind == FLUID) & state.free & (state.x[:, 0] < th.width))[0]
    layer_of = np.clip(((state.x[stripe, 1] - th.y_lo) // th.layer).astype(int), 0, th.n_layers - 1)
    dv0, K_a, p0 = _thermal(state, stripe, layer_of, th.n_layers)
    K0 = len(stripe) * th.kT
    c = 1.0 if tau_steps is None else 1.0 / tau_steps
    k = np.sqrt(1.0 + c * (K0 / K_a - 1.0))
    assert len(stripe) > 20 and abs(k - 1.0) > 1e-3                  # a real rescaling of a real stripe
    v = plain(state, th)
    after = ParticleState(x=state.x, v=v, m=state.m, kind=state.kind, fixed=state.fixed)
    dv1, K1, p1 = _thermal(after, stripe, layer_of, th.n_layers)
    assert np.allclose(dv1, k * dv0, rtol=1e-12, atol=1e-12)           # one factor for every particle
    assert K1 == pytest.approx(K_a + c * (K0 - K_a), rel=1e-12)        # (16); = K0 for tau = dt
    assert np.allclose(p1, p0, rtol=1e-12, atol=1e-12)                 # layer momenta unchanged
    outside = np.setdiff1d(np.arange(state.n), stripe)
    assert np.array_equal(v[outside], state.v[outside])


@pytest.mark.parametrize("impl", ["plain", "fast"])
def test_a_stripe_without_thermal_motion_is_left_alone(impl):
    """One particle per layer: its velocity is the layer's stream velocity, K_a = 0, nothing to scale."""
    rng = np.random.default_rng(0)
    th = StripeBerendsen(kT=1.0, width=1.0, layer=1.0, y_lo=0.0, y_hi=3.0)
    for _ in range(20):
        x = np.column_stack([rng.uniform(0, 1, 3), np.arange(3) + 0.5])
        v0 = rng.normal(size=(3, 2))
        state = ParticleState(x=x, v=v0.copy(), m=rng.uniform(0.5, 2.0, 3), kind=FLUID)   # (v is not copied)
        if impl == "plain":
            v = plain(state, th)
        else:
            th.apply(SimpleNamespace(state=state))
            v = state.v
        assert np.abs(v - v0).max() < 1e-12
