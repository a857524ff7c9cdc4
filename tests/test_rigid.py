"""Rigid multisphere disks (refsim.rigid, section 3.1, eq. 15).

Contracts: the two-ring disk of figure 1 reaches the radius R and is centred; the body force and
torque are the sums over the members of F_k and (r_k - r_i) x F_k; the kick is m_p dV = F dt,
Theta_p d(omega) = T dt; members are placed rigidly (x_k = X + R(phi) o_k, v_k = V + omega x arm);
two disks colliding under the leap-frog conserve total momentum and angular momentum to round-off
while their members keep their mutual distances.
"""
from types import SimpleNamespace

import numpy as np
import pytest

from refsim.box import Box
from refsim.rigid import RigidBodies, disk_members
from refsim.simulation import LeapFrog, Simulation
from refsim.state import PROPPANT, ParticleState

from toys import Toy


@pytest.mark.parametrize("ratio", [0.6, 1.6, 2.5, 4.0, 7.3])
def test_disk_members_reach_the_radius_and_are_centred(ratio):
    s = 0.7
    R = ratio * s
    o = disk_members(R, s)
    r = np.hypot(o[:, 0], o[:, 1])
    assert np.abs(o.sum(axis=0)).max() < 1e-12 * len(o) * R             # centre of mass at the centre
    if R >= s:                                                          # an outer ring of >= 3 members
        assert r.max() + 0.5 * s == pytest.approx(R, rel=1e-12)         # the member surfaces reach R
        outer = o[np.isclose(r, R - 0.5 * s)]
        gaps = np.hypot(*(outer - np.roll(outer, 1, axis=0)).T)
        assert 0.8 * s < gaps.min() and gaps.max() < 1.25 * s          # about a spacing apart
        assert np.count_nonzero(r < 0.5 * s) <= 1                      # at most one central member
    else:
        assert np.array_equal(o, np.zeros((1, 2)))                       # a small disk: one member
    for bad in ((0.0, s), (R, 0.0), (-R, s)):
        with pytest.raises(ValueError):
            disk_members(*bad)


def bodies_at(pos, vel, omega, R, spacing, mass, angle=None):
    """Disks of radius R at ``pos`` and the ParticleState of their members (density-free masses)."""
    pos = np.asarray(pos, float)
    nb = len(pos)
    o = disk_members(R, spacing)
    k = len(o)
    b = RigidBodies(members=np.arange(nb * k), owner=np.repeat(np.arange(nb), k), offsets=np.tile(o, (nb, 1)),
                    pos=pos.copy(), vel=np.asarray(vel, float).copy(), omega=np.asarray(omega, float).copy(),
                    angle=np.zeros(nb) if angle is None else np.asarray(angle, float).copy(),
                    mass=np.full(nb, mass), inertia=np.full(nb, 0.5 * mass * R * R), radius=np.full(nb, R))
    st = ParticleState(x=np.zeros((nb * k, 2)), v=np.zeros((nb * k, 2)), m=mass / k, kind=PROPPANT, body=b.owner)
    return b, st


def random_bodies(rng, nb=3):
    b, st = bodies_at(rng.uniform(5, 15, (nb, 2)), rng.normal(size=(nb, 2)), rng.normal(size=nb), 2.0, 0.5,
                      3.0, angle=rng.uniform(-4, 4, nb))
    perm = rng.permutation(len(b.members))                  # members in any order of the particles
    b.members = b.members[perm]
    b.owner, b.offsets = b.owner[perm], b.offsets[perm]
    return b, st


def test_force_and_torque_are_the_sums_over_members():
    rng = np.random.default_rng(1)
    b, st = random_bodies(rng)
    f = rng.normal(size=(st.n, 2))
    for _ in range(2):                                      # the second pass: after the angles changed
        F, T = b.force_torque(f)
        for i in range(b.n):
            mine = b.owner == i
            c, s = np.cos(b.angle[i]), np.sin(b.angle[i])
            arm = b.offsets[mine] @ np.array([[c, s], [-s, c]])   # R(phi) o
            fk = f[b.members[mine]]
            assert np.allclose(F[i], fk.sum(axis=0), rtol=1e-13, atol=1e-13)
            assert T[i] == pytest.approx(np.sum(arm[:, 0] * fk[:, 1] - arm[:, 1] * fk[:, 0]), rel=1e-12)
        b.angle += rng.uniform(0.1, 1.0, b.n)


def test_place_is_a_rigid_motion():
    rng = np.random.default_rng(2)
    b, st = random_bodies(rng)
    box = Box(20.0, 0.0, 20.0, periodic_y=True)
    b.place(st, box)
    for i in range(b.n):
        mine = b.owner == i
        x, v = st.x[b.members[mine]], st.v[b.members[mine]]
        arm = box.displacement(x - b.pos[i])
        assert np.allclose(np.hypot(*arm.T), np.hypot(*b.offsets[mine].T), rtol=0, atol=1e-12)
        rel = v - b.vel[i]
        assert np.allclose(rel, b.omega[i] * np.column_stack([-arm[:, 1], arm[:, 0]]), atol=1e-12)
        m = st.m[b.members[mine]]
        assert np.allclose((m[:, None] * v).sum(0) / m.sum(), b.vel[i], atol=1e-12)   # V is the members' mean


def test_kick_follows_eq_15():
    """A force spread evenly on the members pushes the centre only; a couple turns the disk only."""
    rng = np.random.default_rng(3)
    b, st = random_bodies(rng, nb=2)
    counts = np.bincount(b.owner)
    F = rng.normal(size=(b.n, 2))
    f = np.zeros((st.n, 2))
    f[b.members] = F[b.owner] / counts[b.owner, None]
    v0, w0, h = b.vel.copy(), b.omega.copy(), 0.37
    b.kick(f, h)
    assert np.allclose(b.vel, v0 + h * F / b.mass[:, None], rtol=1e-13, atol=1e-13)
    assert np.allclose(b.omega, w0, rtol=0, atol=1e-13)
    arm = b.arms()
    tau = rng.normal(size=b.n)                               # tangential forces, |arm| F_k summing to tau
    r2 = np.einsum("ij,ij->i", arm, arm)
    share = np.divide(tau[b.owner], r2 * counts[b.owner], out=np.zeros(len(r2)), where=r2 > 0)
    f[:] = 0.0
    f[b.members] = share[:, None] * np.column_stack([-arm[:, 1], arm[:, 0]])
    v1, w1 = b.vel.copy(), b.omega.copy()
    b.kick(f, h)
    assert np.allclose(b.vel, v1, rtol=0, atol=1e-12)
    nonzero = np.bincount(b.owner, r2 > 0) / counts                      # members off the centre
    assert np.allclose(b.omega, w1 + h * tau * nonzero / b.inertia, rtol=1e-12)


def collision():
    """Two disks (R = 2.5 a, two rings) hitting off-centre in a large periodic box, far from its
    edges; the members repel by the contact force (14) of the toy method (a = f = 3, m_fluid = 9)."""
    toy = Toy().build(SimpleNamespace(n_particles=400, concentration=0.1, proppant=None), np.random.default_rng(0))
    contact = toy.forces[1]
    a = contact.a
    R, L, v = 2.5 * a, 40 * a, 0.25
    c = np.array([L / 2, L / 2])
    pos = [c - [R + 0.9 * a, 0.4 * R], c + [R + 0.9 * a, 0.4 * R]]
    b, st = bodies_at(pos, [[v, 0.02], [-v, -0.01]], [0.01, -0.03], R, a, 2 * np.pi * R * R)
    box = Box(L, 0.0, L, periodic_y=True)
    b.place(st, box)
    sim = Simulation(st, box, [contact], LeapFrog(toy.dt), bodies=b, skin=0.3 * a)
    return sim


def _member_distances(sim):
    b, x = sim.bodies, sim.state.x
    out = []
    for i in range(b.n):
        xm = x[b.members[b.owner == i]]
        out.append(np.hypot(*(xm[:, None] - xm[None]).transpose(2, 0, 1)))
    return out


def test_colliding_disks_conserve_momentum_and_angular_momentum():
    sim = collision()
    b = sim.bodies
    P0, L0, E0 = sim.momentum(), sim.angular_momentum(), sim.total_energy()
    p_scale = np.sum(b.mass * np.hypot(*b.vel.T))
    L_scale = np.sum(b.mass * np.hypot(*b.pos.T) * np.hypot(*b.vel.T))
    D0, v0, w0 = _member_distances(sim), b.vel.copy(), b.omega.copy()
    for _ in range(8):
        sim.run(100)
        for d, d0 in zip(_member_distances(sim), D0):
            assert np.abs(d - d0).max() < 1e-10 * sim.forces[0].a              # members stay rigid
    assert np.abs(sim.momentum() - P0).max() < 1e-13 * p_scale
    assert abs(sim.angular_momentum() - L0) < 1e-13 * L_scale
    assert np.abs(b.vel - v0).max() > 0.3 * np.abs(v0).max()                   # they did collide ...
    assert np.abs(b.omega - w0).max() > 0.1 * np.abs(w0).max()                 # ... and exchanged spin
    assert sim.kinetic_energy() == pytest.approx(E0, rel=1e-4)                 # elastic (measured 6e-6)
