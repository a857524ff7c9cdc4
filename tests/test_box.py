"""The box (refsim.box): periodic along x, optionally along y.

Contracts: ``Box.wrap`` folds positions into the cell by whole periods and is idempotent;
``Box.displacement`` is the minimum image (the shortest of all periodic images, checked by brute
force over images, so |d| <= half a period per periodic axis) and is exactly odd (Newton's third
law of every pair force rests on it); both work in place; an empty or non-finite box is refused.
"""
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from refsim.box import Box

coord = st.floats(-1e3, 1e3, allow_nan=False)


@st.composite
def boxes(draw):
    lx = draw(st.floats(0.5, 50.0))
    y_lo = draw(st.floats(-20.0, 20.0))
    return Box(lx, y_lo, y_lo + draw(st.floats(0.5, 50.0)), draw(st.booleans()))


def points(n_max=20):
    return st.integers(1, n_max).flatmap(lambda n: arrays(np.float64, (n, 2), elements=coord))


@pytest.mark.property
@given(boxes(), points())
def test_wrap_folds_by_whole_periods_into_the_cell(box, x):
    x0 = x.copy()
    out = box.wrap(x)
    assert out is x                                                     # in place
    assert np.all((0.0 <= x[:, 0]) & (x[:, 0] <= box.lx))
    turns = (x0[:, 0] - x[:, 0]) / box.lx
    assert np.allclose(turns, np.rint(turns), atol=1e-9)
    if box.periodic_y:
        assert np.all((box.y_lo <= x[:, 1]) & (x[:, 1] <= box.y_hi))
        turns = (x0[:, 1] - x[:, 1]) / box.ly
        assert np.allclose(turns, np.rint(turns), atol=1e-9)
    else:
        assert np.array_equal(x[:, 1], x0[:, 1])                        # walls: y untouched


@pytest.mark.property
@given(boxes(), points())
def test_wrap_is_idempotent_and_keeps_points_inside_the_cell(box, x):
    once = box.wrap(x.copy())
    twice = box.wrap(once.copy())
    # the same point of the cell (an x of exactly lx may fold to 0: see the xfail below)
    assert np.abs(box.displacement(twice - once)).max() <= 1e-12 * (1.0 + np.abs(x).max())
    inside = once[:, 0] < box.lx
    assert np.array_equal(twice[inside, 0], once[inside, 0])            # x inside [0, lx): bit for bit


def test_wrap_of_a_tiny_negative_x_lies_in_the_half_open_cell():
    """x % lx is lx itself for a tiny negative x; wrap puts it at 0 (the same point)."""
    box = Box(1.0, 0.0, 1.0)
    x = box.wrap(np.array([[-1e-17, 0.5], [-0.25, 0.5], [1.0, 0.5]]))
    assert 0.0 <= x[:, 0].min() and x[:, 0].max() < box.lx
    assert x[:, 0].tolist() == [0.0, 0.75, 0.0]


def _brute_minimum_image(d, box, images=3):
    """The shortest of the separations d + (i lx, j ly) over |i|, |j| <= images."""
    ks = np.arange(-images, images + 1)
    ky = ks if box.periodic_y else np.zeros(1)
    shifts = np.array([[i * box.lx, j * box.ly] for i in ks for j in ky])
    cand = d[:, None, :] + shifts[None]
    return np.min(np.hypot(cand[..., 0], cand[..., 1]), axis=1)


fractions = st.integers(1, 20).flatmap(lambda n: arrays(np.float64, (n, 2), elements=st.floats(-3.0, 3.0)))


@pytest.mark.property
@given(boxes(), fractions)
def test_displacement_is_the_shortest_image(box, frac):
    d_in = frac * np.array([box.lx, box.ly])                 # up to three periods, half-period ties included
    d = box.displacement(d_in.copy())
    r = np.hypot(d[:, 0], d[:, 1])
    assert np.allclose(r, _brute_minimum_image(d_in, box, images=4), rtol=1e-12, atol=0)
    assert np.all(np.abs(d[:, 0]) <= 0.5 * box.lx * (1 + 1e-12))
    if box.periodic_y:
        assert np.all(np.abs(d[:, 1]) <= 0.5 * box.ly * (1 + 1e-12))
    else:
        assert np.array_equal(d[:, 1], d_in[:, 1])                      # no image across the walls
    for ax, period in ((0, box.lx), (1, box.ly)):
        turns = (d_in[:, ax] - d[:, ax]) / period
        assert np.allclose(turns, np.rint(turns), atol=1e-9)            # moved by whole periods only


@pytest.mark.property
@given(boxes(), points())
def test_displacement_is_exactly_odd_and_in_place(box, d):
    ties = (np.arange(-3, 3)[:, None] + 0.5) * np.array([box.lx, box.ly])     # exactly half a period
    d = np.vstack([d, ties])
    plus = d.copy()
    assert box.displacement(plus) is plus
    minus = box.displacement(-d)
    assert np.array_equal(minus, -plus)                                 # d_ji = -d_ij to the bit


def test_box_sizes_and_refusals():
    box = Box(4.0, -1.0, 2.0)
    assert box.ly == 3.0 and box.area == 12.0 and not box.periodic_y
    for bad in (dict(lx=0.0), dict(lx=-1.0), dict(lx=np.inf), dict(lx=np.nan),
                dict(y_hi=-1.0), dict(y_hi=-2.0), dict(y_lo=np.nan), dict(y_hi=np.inf)):
        kw = dict(lx=4.0, y_lo=-1.0, y_hi=2.0) | bad
        with pytest.raises(ValueError, match="box"):
            Box(**kw)
    with pytest.raises(AttributeError):                                  # frozen: a box is a value
        box.lx = 5.0
