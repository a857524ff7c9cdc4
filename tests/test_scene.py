"""The channel scene: counts, wall rows, placed concentration (29), initial profile (9)."""
import numpy as np
import pytest
from hypothesis import given, strategies as st

from refsim.channel import build_channel, place_disks, poiseuille_velocity, set_flow_profile
from refsim.scene import Scene, SceneError, load_scene, scene_from_mapping, validate
from refsim.state import FLUID, PROPPANT, WALL


def make(n=2500, c=0.15, seed=0, **kw):
    a = 0.3 * np.sqrt(4e4 / n)
    return build_channel(n_particles=n, concentration=c, spacing=0.98 * a, member_spacing=a, mass=1.0,
                         rng=np.random.default_rng(seed), **kw)


def test_counts_and_wall_rows():
    ch = make(n=2500, c=0.0)
    st_ = ch.state
    assert ch.n_side == 50 and ch.n_fluid == 2500
    assert np.count_nonzero(st_.kind == WALL) == 4 * 50            # two rows per wall
    wy = np.unique(np.round(st_.x[st_.kind == WALL, 1] / ch.spacing, 9))
    assert wy.tolist() == [-1.5, -0.5, 50.5, 51.5]
    assert st_.fixed[st_.kind == WALL].all() and not st_.fixed[st_.kind == FLUID].any()
    assert ch.bodies is None
    assert ch.w == pytest.approx(50 * ch.spacing)


@pytest.mark.property
@given(st.floats(0.0, 0.3), st.integers(0, 1000))
def test_placed_concentration_matches_request(c, seed):
    ch = make(n=1600, c=c, seed=seed)
    n_req = round(c * ch.w ** 2 / (np.pi * ch.radius ** 2))
    assert ch.n_proppant == n_req
    assert ch.concentration == pytest.approx(np.pi * ch.radius ** 2 * n_req / ch.w ** 2, rel=1e-12)  # (29)
    # |c_placed - c| is at most half a disk's share
    assert abs(ch.concentration - c) <= 0.5 * np.pi * ch.radius ** 2 / ch.w ** 2 + 1e-12
    if ch.bodies is not None:
        gap, _, _ = ch.bodies.min_gap(ch.box)
        assert gap >= 0.5 * ch.member_spacing - 1e-9
        y = ch.bodies.pos[:, 1]
        assert (y >= ch.radius).all() and (y <= ch.w - ch.radius).all()
        # no fluid particle inside a disk
        fl = ch.state.x[ch.state.kind == FLUID]
        d = fl[:, None, :] - ch.bodies.pos[None]
        d[..., 0] -= ch.w * np.rint(d[..., 0] / ch.w)
        assert np.hypot(d[..., 0], d[..., 1]).min() >= ch.radius
        # members reach the disk surface
        assert ch.state.x[ch.state.kind == PROPPANT].shape[0] == len(ch.bodies.members)


def test_density_33():
    ch = make(n=1600, c=0.2, seed=3)
    m_p = 2.0 * ch.rho_f * np.pi * ch.radius ** 2
    assert ch.m_p == pytest.approx(m_p)
    assert ch.rho_s == pytest.approx((ch.n_fluid * 1.0 + ch.n_proppant * m_p) / ch.w ** 2)


def test_impossible_concentration_is_a_clear_error():
    with pytest.raises(SceneError, match="concentration"):
        place_disks(200, 1.0, 20.0, 0.1, 0.1, np.random.default_rng(0), max_attempts=2000)


def test_initial_profile_is_poiseuille():
    ch = make(n=900, c=0.1, seed=1)
    set_flow_profile(ch, 0.2)
    fl = ch.state.kind == FLUID
    y = ch.state.x[fl, 1]
    np.testing.assert_allclose(ch.state.v[fl, 0], 0.2 * (1 - (2 * y / ch.w - 1) ** 2), rtol=0, atol=1e-15)
    assert ch.state.v[ch.state.kind == WALL].max() == 0.0
    b = ch.bodies
    np.testing.assert_allclose(b.vel[:, 0], poiseuille_velocity(b.pos[:, 1], ch.w, 0.2), atol=1e-15)
    # members move rigidly with the body
    arm = ch.state.x[b.members] - b.pos[b.owner]
    vm = ch.state.v[b.members]
    np.testing.assert_allclose(vm[:, 0], b.vel[b.owner, 0] - b.omega[b.owner] * arm[:, 1], atol=1e-14)


def test_explicit_proppant_checked():
    ch = make(n=900, c=0.0)
    R = ch.radius
    with pytest.raises(SceneError, match="proppant"):
        make(n=900, proppant=[(10.0, 0.5 * R)])
    with pytest.raises(SceneError, match="proppant"):
        make(n=900, proppant=[(10.0, 20.0), (10.0 + R, 20.0)])
    ok = make(n=900, proppant=[(10.0, 20.0), (10.0 + 2.05 * R, 20.0)])
    assert ok.n_proppant == 2


@pytest.mark.parametrize("field,value,word", [
    ("concentration", -0.1, "concentration"), ("concentration", 0.9, "concentration"),
    ("n_particles", 10, "n_particles"), ("n_particles", 2.5, "n_particles"), ("seed", -1, "seed"),
    ("steps", 0, "steps"), ("time", float("nan"), "time"), ("init", "warm", "init"),
    ("dt", -1.0, "dt"), ("rtol", 0.0, "rtol"), ("concentration", "lots", "concentration"),
    ("until_steady", "yes", "until_steady"),
])
def test_bad_fields_named(field, value, word):
    with pytest.raises(SceneError) as e:
        validate(Scene(**{field: value}))
    assert word in str(e.value) and repr(value) in str(e.value)


def test_unknown_key_and_toml(tmp_path):
    with pytest.raises(SceneError, match="colour"):
        scene_from_mapping({"colour": "red"})
    p = tmp_path / "s.toml"
    p.write_text('method = "pd"\nconcentration = 0.1\nn_particles = 900\nseed = 3\n')
    s = validate(load_scene(p))
    assert (s.concentration, s.n_particles, s.seed) == (0.1, 900, 3)
    p.write_text("concentration = = 1")
    with pytest.raises(SceneError, match="TOML"):
        load_scene(p)


@pytest.mark.parametrize("n_side", [40, 100])
def test_dense_placement_reaches_c_05_without_overlap(n_side):
    """Past RSA's jamming the overlap removal places c = 0.5 at R/w = 1/20 with the 0.5 a gaps, the
    same for the same seed; and below it RSA alone places the disks (placements of c <= 0.3 as before)."""
    from refsim import channel
    w = 60.0
    a = w / n_side
    R = 0.05 * w
    n = int(round(0.5 * w * w / (np.pi * R * R)))
    pos = place_disks(n, R, w, 0.5 * a, 0.5 * a, np.random.default_rng(7), max_attempts=2000)
    d = pos[:, None] - pos[None]
    d[..., 0] -= w * np.rint(d[..., 0] / w)
    r = np.hypot(d[..., 0], d[..., 1]) + np.eye(n) * 1e9
    assert r.min() >= (2 * R + 0.5 * a) * (1 - 1e-8)
    assert pos[:, 1].min() >= R + 0.5 * a - 1e-12 and pos[:, 1].max() <= w - R - 0.5 * a + 1e-12
    assert np.array_equal(pos, place_disks(n, R, w, 0.5 * a, 0.5 * a, np.random.default_rng(7), max_attempts=2000))
    def no_push(*_a, **_k):
        raise AssertionError("RSA should have placed these")
    orig = channel.push_apart
    channel.push_apart = no_push
    try:
        for seed in range(5):
            place_disks(int(round(0.3 * w * w / (np.pi * R * R))), R, w, 0.5 * a, 0.5 * a, np.random.default_rng(seed))
    finally:
        channel.push_apart = orig


def test_more_disks_than_a_hexagonal_packing_holds_is_refused_at_once():
    with pytest.raises(SceneError, match="hexagonal"):
        place_disks(120, 3.0, 60.0, 0.3, 0.3, np.random.default_rng(0))


def test_the_kernel_field_is_checked_here_and_its_availability_in_kernels():
    """scene.py names the kernels (KERNELS, check_kernel) and imports no refsim.kernels: the import runs
    one way, kernels -> scene (whether numba runs here is refsim.kernels.resolve's, which refsim.make_scene
    calls)."""
    import ast
    from pathlib import Path

    import refsim.scene as S
    from refsim import kernels
    with pytest.raises(SceneError, match="kernel"):
        validate(Scene(kernel="fast"))
    with pytest.raises(SceneError, match="kernel"):
        kernels.resolve("fast")
    assert S.check_kernel("auto") == "auto" and kernels.resolve("numpy") == "numpy"
    tree = ast.parse(Path(S.__file__).read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert "kernels" not in imported and "refsim.kernels" not in imported
