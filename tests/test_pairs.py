"""Neighbour pairs equal brute force, including pairs across the periodic boundary."""
import numpy as np
import pytest
from hypothesis import given, strategies as st

from refsim.box import Box
from refsim.pairs import NeighbourList, pairs_brute, pairs_cells, pairs_kdtree
from refsim.state import ParticleState


def as_set(p):
    return set(map(tuple, np.sort(np.asarray(p), axis=1).tolist()))


@st.composite
def configs(draw):
    lx = draw(st.floats(3.0, 20.0))
    ly = draw(st.floats(3.0, 20.0))
    n = draw(st.integers(2, 150))
    periodic_y = draw(st.booleans())
    seed = draw(st.integers(0, 2**31))
    cutoff = draw(st.floats(0.2, min(lx, ly) / 2 - 0.01))
    rng = np.random.default_rng(seed)
    x = rng.random((n, 2)) * [lx, ly]
    # particles exactly on the boundary and a pair straddling the periodic boundary
    k = draw(st.integers(0, min(4, n - 1)))
    x[:k, 0] = draw(st.sampled_from([0.0, lx * (1 - 1e-16)]))
    if n >= 2:
        x[-1] = [lx - 0.25 * cutoff, ly / 2]
        x[-2] = [0.25 * cutoff, ly / 2]
    return Box(lx, 0.0, ly, periodic_y), x, cutoff


@pytest.mark.property
@given(configs())
def test_kdtree_and_cells_equal_brute_force(cfg):
    box, x, cutoff = cfg
    ref = as_set(pairs_brute(x, box, cutoff))
    assert as_set(pairs_kdtree(x, box, cutoff)) == ref
    assert as_set(pairs_cells(x, box, cutoff)) == ref


def test_pair_across_boundary_found_once():
    box = Box(10.0, 0.0, 10.0)
    x = np.array([[0.1, 5.0], [9.9, 5.0], [5.0, 5.0]])
    for finder in (pairs_kdtree, pairs_cells, pairs_brute):
        assert as_set(finder(x, box, 0.5)) == {(0, 1)}


@pytest.mark.property
@given(st.integers(0, 10_000), st.floats(0.05, 0.6))
def test_verlet_list_contains_every_pair_within_cutoff(seed, skin):
    """Moving particles by less than skin/2 keeps the list complete; beyond, it rebuilds."""
    rng = np.random.default_rng(seed)
    box = Box(8.0, 0.0, 8.0, periodic_y=True)
    x = rng.random((120, 2)) * 8.0
    stt = ParticleState(x=x, v=np.zeros_like(x), m=1.0, kind=0)
    nl = NeighbourList(1.0, skin)
    for _ in range(6):
        pairs = nl.update(stt, box)
        inside = pairs.r < 1.0
        got = as_set(np.column_stack([pairs.i[inside], pairs.j[inside]]))
        assert got == as_set(pairs_brute(stt.x, box, 1.0))
        stt.x += rng.normal(scale=0.3 * skin, size=stt.x.shape)
        box.wrap(stt.x)


def test_fixed_pairs_and_same_body_pairs_excluded():
    box = Box(10.0, 0.0, 10.0)
    x = np.array([[1.0, 1.0], [1.5, 1.0], [5.0, 5.0], [5.5, 5.0], [5.2, 5.4]])
    stt = ParticleState(x=x, v=np.zeros_like(x), m=1.0, kind=[1, 1, 2, 2, 0], body=[-1, -1, 0, 0, -1])
    p = NeighbourList(1.0, 0.0).build(stt, box)
    assert as_set(np.column_stack([p.i, p.j])) == {(2, 4), (3, 4)}


@pytest.mark.property
@given(st.integers(0, 10_000), st.floats(0.1, 0.6), st.floats(-3.0, 3.0), st.floats(0.0, 0.3),
       st.floats(0.02, 0.4))
def test_verlet_list_complete_under_drift_and_shear(seed, skin, drift, shear, noise):
    """The drift-blind rebuild rule and the edge-only periodic image keep every pair within the
    cut-off, with the right separations, in a walled box under uniform drift plus shear plus noise;
    a pure drift never triggers a rebuild until ``max_drift``."""
    rng = np.random.default_rng(seed)
    box = Box(30.0, 0.0, 10.0)
    x = rng.random((300, 2)) * [30.0, 10.0]
    stt = ParticleState(x=x, v=np.zeros_like(x), m=1.0, kind=0)
    nl = NeighbourList(1.0, skin)
    for _ in range(12):
        pairs = nl.update(stt, box)
        exact = box.displacement(stt.x[pairs.i] - stt.x[pairs.j])
        np.testing.assert_allclose(pairs.dr, exact, atol=1e-12)
        np.testing.assert_allclose(pairs.r, np.hypot(exact[:, 0], exact[:, 1]), atol=1e-12)
        inside = pairs.r < 1.0
        assert as_set(np.column_stack([pairs.i[inside], pairs.j[inside]])) == as_set(pairs_brute(stt.x, box, 1.0))
        step = drift * skin + shear * skin * (stt.x[:, 1] - 5.0) / 5.0
        stt.x[:, 0] += step
        stt.x += rng.normal(scale=noise * skin, size=stt.x.shape)
        stt.x[:, 1] = np.clip(stt.x[:, 1], 0.0, 10.0)
        box.wrap(stt.x)


def test_uniform_drift_does_not_rebuild():
    box = Box(30.0, 0.0, 10.0)
    x = np.random.default_rng(1).random((200, 2)) * [30.0, 10.0]
    stt = ParticleState(x=x, v=np.zeros_like(x), m=1.0, kind=0)
    nl = NeighbourList(1.0, 0.4)
    nl.update(stt, box)
    moved = 0.0
    while moved + 0.1 < nl.max_drift:
        stt.x[:, 0] += 0.1
        moved += 0.1
        box.wrap(stt.x)
        nl.update(stt, box)
    assert nl.n_builds == 1           # the textbook rule would have rebuilt after 0.2
    stt.x[:, 0] += 0.2
    box.wrap(stt.x)
    nl.update(stt, box)
    assert nl.n_builds == 2


@pytest.mark.parametrize("method", ["pd", "sph"])
def test_pair_separations_stay_exact_when_a_disk_crosses_the_periodic_edge(method):
    """Members are folded into the cell like every particle, so the edge-only periodic image
    of the pair list stays exact while a disk's members cross x = 0 (regression: members were
    placed unwrapped and jumped by lx when their body wrapped)."""
    import refsim
    from refsim.registry import get_method
    sc = refsim.make_scene(method=method, n_particles=1600, concentration=0.2, seed=3, steps=1)
    sim = get_method(method).build(sc, np.random.default_rng(3))
    b, st, box = sim.bodies, sim.state, sim.box
    k = int(np.argmax(b.vel[:, 0]))
    shift = box.lx - b.pos[k, 0] - 0.02 * b.vel[k, 0] * sim.dt * 5 - 1e-3
    st.x[:, 0] += shift
    b.pos[:, 0] += shift
    box.wrap(st.x)
    box.wrap(b.pos)
    b.place(st, box)
    sim.nlist.pairs = None
    sim.needs_forces = True
    x_start = b.pos[k, 0]
    for _ in range(40):
        sim.run(5)
        p = sim.nlist.pairs
        np.testing.assert_allclose(p.dr, box.displacement(st.x[p.i] - st.x[p.j]), atol=1e-12)
        assert st.x[:, 0].min() >= 0.0 and st.x[:, 0].max() < box.lx
    assert b.pos[k, 0] < x_start          # the disk did cross the edge



@pytest.mark.parametrize("seed, n_kinds", [(0, 3), (1, 3), (2, 4)])
def test_grouped_pairs_and_their_selection_equal_the_plain_definition(seed, n_kinds):
    """A built list is the finder's pairs minus fixed-fixed and same-body pairs, stably sorted by
    kind category (CATEGORY_ORDER, other kinds after them), and Pairs.select (from the category
    offsets when there are no pairs of other kinds) gives the pairs whose kinds are asked for."""
    from refsim.pairs import CATEGORY_ORDER
    rng = np.random.default_rng(seed)
    box = Box(12.0, 0.0, 8.0)
    n = 400
    x = rng.random((n, 2)) * [12.0, 8.0]
    kind = rng.integers(0, n_kinds, n)             # kind 3: outside CATEGORY_ORDER
    body = np.where(kind == 2, rng.integers(0, 5, n), -1)
    stt = ParticleState(x=x, v=np.zeros_like(x), m=1.0, kind=kind, body=body, fixed=kind == 1)
    found = pairs_kdtree(stt.x, box, 1.2)
    i, j = found[:, 0], found[:, 1]
    keep = ~((kind[i] == 1) & (kind[j] == 1)) & ~((body[i] >= 0) & (body[i] == body[j]))
    cats = [tuple(sorted(c)) for c in zip(kind[i].tolist(), kind[j].tolist())]
    rank = np.array([CATEGORY_ORDER.index(c) if c in CATEGORY_ORDER else len(CATEGORY_ORDER) for c in cats])
    order = np.nonzero(keep)[0][np.argsort(rank[keep], kind="stable")]
    got = NeighbourList(1.2, 0.0).build(stt, box)
    np.testing.assert_array_equal(got.i, i[order])
    np.testing.assert_array_equal(got.j, j[order])
    ki, kj = kind[got.i], kind[got.j]
    for key, kinds in enumerate((((0, 0),), ((0, 0), (0, 1), (0, 2)), ((2, 1), (2, 2)), ((1, 0), (2, 2)),
                                 ((0, 3),), ((3, 3),))):
        want = np.zeros(len(got), bool)
        for a, b in kinds:
            want |= ((ki == a) & (kj == b)) | ((ki == b) & (kj == a))
        sel = got.select(key, kind, kinds)
        np.testing.assert_array_equal(np.arange(len(got))[sel], np.nonzero(want)[0])


@pytest.mark.parametrize("seed", range(5))
def test_rebuild_rule_is_the_two_largest_midrange_displacements(seed):
    """needs_rebuild says yes exactly when the two largest displacements about the per-component
    midrange add up to more than the skin (or one particle passed max_drift)."""
    rng = np.random.default_rng(seed)
    box = Box(30.0, 0.0, 10.0)
    x = rng.random((300, 2)) * [30.0, 10.0]
    stt = ParticleState(x=x, v=np.zeros_like(x), m=1.0, kind=0)
    nl = NeighbourList(1.0, 0.4)
    nl.build(stt, box)
    for scale in (0.05, 0.1, 0.15, 0.2, 0.3):
        d = rng.normal(scale=scale, size=x.shape) + [0.5, 0.0]     # a drift the rule ignores
        moved = x + d
        e = d - 0.5 * (d.max(axis=0) + d.min(axis=0))
        top = np.sort(np.hypot(e[:, 0], e[:, 1]))[-2:]
        big = np.hypot(d[:, 0], d[:, 1]).max()
        want = big > nl.max_drift or (big > 0.5 * nl.skin and top.sum() > nl.skin)
        assert nl.needs_rebuild(moved, box) == want
