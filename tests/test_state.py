"""The particle state (refsim.state): a structure of arrays with the invariants the run loop relies on.

Contracts: every per-particle array has length N and its dtype (positions float64 (N, 2), kinds
int8, body indices int64); scalars broadcast; walls are fixed unless told otherwise; ``free`` is
"not fixed and not in a body", ``mobile`` is "not fixed"; ``copy`` and a masked ``subset`` own
their arrays (changing them leaves the original as it was).
"""
import numpy as np
import pytest

from refsim.state import FLUID, KIND_NAMES, PROPPANT, WALL, ParticleState


def mixed(n=7, seed=0):
    rng = np.random.default_rng(seed)
    kind = np.array([FLUID, WALL, PROPPANT, FLUID, PROPPANT, WALL, FLUID][:n])
    body = np.where(kind == PROPPANT, np.cumsum(kind == PROPPANT) - 1, -1)
    return ParticleState(x=rng.uniform(size=(n, 2)), v=rng.normal(size=(n, 2)), m=rng.uniform(1, 2, n),
                         kind=kind, body=body)


def test_scalars_broadcast_and_dtypes_are_fixed():
    s = ParticleState(x=[0.0, 1.0, 2.0, 3.0, 4.0, 5.0], v=np.zeros(6), m=2, kind=FLUID)
    assert s.n == 3 and s.x.shape == s.v.shape == s.f.shape == (3, 2)
    assert s.x.dtype == np.float64 and s.x.flags.c_contiguous
    assert s.m.dtype == np.float64 and np.array_equal(s.m, [2.0, 2.0, 2.0])
    assert s.kind.dtype == np.int8 and np.array_equal(s.kind, [FLUID] * 3)
    assert s.body.dtype == np.int64 and np.array_equal(s.body, [-1, -1, -1])
    assert np.array_equal(s.x[1], [2.0, 3.0]) and not s.f.any()
    assert set(KIND_NAMES) == {FLUID, WALL, PROPPANT} and len(set(KIND_NAMES.values())) == 3


def test_walls_are_fixed_by_default_and_the_masks_follow():
    s = mixed()
    assert np.array_equal(s.fixed, s.kind == WALL)
    assert np.array_equal(s.mobile, s.kind != WALL)
    assert np.array_equal(s.free, s.kind == FLUID)                 # members move with their body
    moving_wall = ParticleState(x=np.zeros((2, 2)), v=np.zeros((2, 2)), m=1.0, kind=WALL, fixed=[False, True])
    assert np.array_equal(moving_wall.free, [True, False]) and np.array_equal(moving_wall.mobile, [True, False])


def test_inconsistent_lengths_are_refused():
    x = np.zeros((3, 2))
    with pytest.raises(ValueError):
        ParticleState(x=x, v=np.zeros((2, 2)), m=1.0, kind=FLUID)
    with pytest.raises(ValueError):
        ParticleState(x=x, v=x, m=[1.0, 2.0], kind=FLUID)
    with pytest.raises(ValueError):
        ParticleState(x=x, v=x, m=1.0, kind=[FLUID, WALL])
    with pytest.raises(ValueError):
        ParticleState(x=x, v=x, m=1.0, kind=FLUID, f=np.zeros((4, 2)))


def _arrays(s):
    return {k: getattr(s, k) for k in ("x", "v", "m", "kind", "fixed", "body", "f")}


def test_copy_is_equal_and_independent():
    s = mixed()
    s.f[:] = 3.0
    before = {k: a.copy() for k, a in _arrays(s).items()}
    c = s.copy()
    for k, a in _arrays(c).items():
        assert np.array_equal(a, before[k]) and a.dtype == before[k].dtype, k
        assert not np.shares_memory(a, getattr(s, k)), k
        a[...] = 0 if a.dtype != bool else ~a
    for k, a in _arrays(s).items():
        assert np.array_equal(a, before[k]), k


@pytest.mark.parametrize("select", [lambda s: s.kind != WALL, lambda s: np.array([4, 0, 2])])
def test_subset_keeps_the_selected_rows_in_order(select):
    s = mixed()
    sel = select(s)
    sub = s.subset(sel)
    idx = np.arange(s.n)[sel]
    assert sub.n == len(idx)
    for k, a in _arrays(sub).items():
        assert np.array_equal(a, getattr(s, k)[idx]), k
        assert not np.shares_memory(a, getattr(s, k)), k
    assert np.array_equal(sub.free, s.free[idx]) and np.array_equal(sub.mobile, s.mobile[idx])
