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
