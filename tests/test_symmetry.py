import itertools

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from tensegrity_gym.symmetry import (
    action_permutation,
    compose,
    observation_permutation,
    stacked_permutations,
    symmetry_group,
)
from tensegrity_gym.topology import PAIRED_CABLES, UNDERACTUATED_CABLES, make_topology

VARIANTS = ("six_bar", "six_bar_paired", "six_bar_underactuated", "center_payload")
ENV_OF = {
    "six_bar": "Tensegrity/SixBar-v0",
    "six_bar_paired": "Tensegrity/SixBarPaired-v0",
    "six_bar_underactuated": "Tensegrity/SixBarUnderactuated-v0",
    "center_payload": "Tensegrity/CenterPayload-v0",
}
# Derived orders: rotations only / with reflection-type maps (payload variant refuses those).
ORDERS = {
    "six_bar": (12, 24),
    "six_bar_paired": (12, 24),
    "six_bar_underactuated": (3, 6),
    "center_payload": (12, 12),
}
CASES = [(v, p) for v in VARIANTS for p in (True, False)]


def tetrahedral_rotations() -> list[np.ndarray]:
    """The 12 rotations of T: even coordinate permutations times sign flips of determinant +1."""
    perms = [np.eye(3)[list(p)] for p in ((0, 1, 2), (1, 2, 0), (2, 0, 1))]
    signs = [np.diag(s) for s in itertools.product((1, -1), repeat=3) if np.prod(s) == 1]
    return [s @ p for p in perms for s in signs]


def same_rotation_sets(a, b) -> bool:
    return len(a) == len(b) and all(any(np.allclose(x, y, atol=1e-12) for y in b) for x in a)


def key(sym):
    return tuple(sym.node_perm.tolist())


# --- group structure ------------------------------------------------------------------------
@pytest.mark.parametrize("variant, proper_only", CASES)
def test_group_axioms_and_order(variant, proper_only):
    group = symmetry_group(make_topology(variant), proper_only)
    assert len(group) == ORDERS[variant][0 if proper_only else 1]
    assert group[0].is_identity
    by_key = {key(g): g for g in group}
    assert len(by_key) == len(group)  # distinct
    for g, h in itertools.product(group, repeat=2):
        gh = compose(g, h)
        assert key(gh) in by_key  # closed
        ref = by_key[key(gh)]  # the composed maps agree with the group element in every field
        for field in ("rotation", "rod_perm", "rod_sign", "cable_perm", "motor_perm", "motor_sign"):
            np.testing.assert_allclose(getattr(gh, field), getattr(ref, field), atol=1e-12)
    for g in group:
        assert any(compose(g, h).is_identity for h in group)  # inverses
    assert all(g.is_proper for g in group) == (proper_only or variant == "center_payload")


def test_six_bar_group_is_the_tetrahedral_group():
    topo = make_topology("six_bar")
    group = symmetry_group(topo)
    # Independent construction of T (order 12) and T_h = T x {I, -I} (order 24).
    t = tetrahedral_rotations()
    assert same_rotation_sets([g.rotation for g in group], t)
    assert same_rotation_sets([g.rotation for g in symmetry_group(topo, False)], t + [-r for r in t])
    # Orbit-stabiliser: node 0 reaches all 12 nodes and only the identity fixes it.
    orbit = {int(g.node_perm[0]) for g in group}
    stabiliser = [g for g in group if g.node_perm[0] == 0]
    assert len(orbit) == 12 and len(stabiliser) == 1 and len(orbit) * len(stabiliser) == len(group)


def test_six_bar_full_group_equals_all_graph_automorphisms():
    # Brute force over node relabelings preserving rods and cables (no geometry): 24 of them.
    topo = make_topology("six_bar")
    rods = {frozenset(map(int, r)) for r in topo.rods}
    cables = {frozenset(map(int, c)) for c in topo.cables}
    found = []

    def extend(perm):
        if len(perm) == 12:
            found.append(tuple(perm))
            return
        j = len(perm)
        for v in set(range(12)) - set(perm):
            if all(
                (frozenset((i, j)) in rods) == (frozenset((perm[i], v)) in rods)
                and (frozenset((i, j)) in cables) == (frozenset((perm[i], v)) in cables)
                for i in range(j)
            ):
                extend([*perm, v])

    extend([])
    assert sorted(found) == sorted(key(g) for g in symmetry_group(topo, False))


def test_paired_and_payload_groups_are_the_six_bar_group():
    six = {key(g) for g in symmetry_group(make_topology("six_bar"))}
    # Independent: every rotation of T maps the cable pairs of the 12-motor variant onto pairs.
    pairs = {frozenset((a - 1, b - 1)) for a, b in PAIRED_CABLES}
    preserving = {
        key(g)
        for g in symmetry_group(make_topology("six_bar"))
        if {frozenset(map(int, g.cable_perm[list(p)])) for p in pairs} == pairs
    }
    assert preserving == six
    assert {key(g) for g in symmetry_group(make_topology("six_bar_paired"))} == six
    payload = symmetry_group(make_topology("center_payload"))
    assert {key(g) for g in payload} == six
    for g in payload:  # inner cable / motor i belongs to node i
        np.testing.assert_array_equal(g.cable_perm[24:], 24 + g.node_perm)
        np.testing.assert_array_equal(g.motor_perm, g.node_perm)
        assert np.all(g.motor_sign == 1)


def test_underactuated_group_is_the_three_fold_rotation_about_one_diagonal():
    six = symmetry_group(make_topology("six_bar"), False)
    loop = set(np.array(UNDERACTUATED_CABLES) - 1)
    keeping = {key(g) for g in six if set(g.cable_perm[list(loop)].tolist()) == loop}
    group = symmetry_group(make_topology("six_bar_underactuated"), False)
    assert {key(g) for g in group} == keeping and len(keeping) == 6  # S6: C3 x {I, -I}
    rotations = [g for g in group if g.is_proper]
    assert len(rotations) == 3
    # The loop's axis is the diagonal (1, 1, -1) (not (1, 1, 1)): fixed by every rotation.
    axis = np.array([1.0, 1.0, -1.0]) / np.sqrt(3)
    for g in rotations:
        np.testing.assert_allclose(g.rotation @ axis, axis, atol=1e-12)


@pytest.mark.parametrize("variant, proper_only", CASES)
def test_maps_rods_cables_and_actuation_consistently(variant, proper_only):
    topo = make_topology(variant)
    p = topo.node_positions(1.0)
    rng = np.random.default_rng(0)
    for g in symmetry_group(topo, proper_only):
        r = g.rotation
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(p @ r.T, p[g.node_perm], atol=1e-12)
        for k, (a, b) in enumerate(topo.rods):
            new = topo.rods[g.rod_perm[k]]
            expected = (g.node_perm[a], g.node_perm[b])[:: int(g.rod_sign[k])]
            assert tuple(new) == tuple(expected)
        assert sorted(g.rod_perm) == list(range(topo.n_rods))
        for c, (a, b) in enumerate(topo.cables):
            assert set(topo.cables[g.cable_perm[c]]) == {g.node_perm[a], g.node_perm[b]}
        assert sorted(g.cable_perm) == list(range(topo.n_cables))
        # Cable rest-length velocities of the relabeled system equal the relabeled velocities.
        idx, sign = action_permutation(g)
        for _ in range(3):
            u = rng.uniform(-1, 1, topo.n_motors)
            v_relabeled = np.empty(topo.n_cables)
            v_relabeled[g.cable_perm] = topo.actuation @ u
            np.testing.assert_allclose(topo.actuation @ (u[idx] * sign), v_relabeled, atol=1e-12)


def test_paired_variant_needs_sign_flips():
    group = symmetry_group(make_topology("six_bar_paired"))
    assert any(np.any(g.motor_sign < 0) for g in group)
    assert all(np.all(g.motor_sign == 1) for g in symmetry_group(make_topology("six_bar")))


# --- observation permutations ---------------------------------------------------------------
@pytest.mark.parametrize("obs_mode", ["state", "sensors"])
@pytest.mark.parametrize("variant", ["six_bar_paired", "center_payload"])
def test_observation_permutations_compose(variant, obs_mode):
    env = gym.make(ENV_OF[variant], obs_mode=obs_mode).unwrapped
    layout, topo = env.obs_layout(), env.topology
    group = symmetry_group(topo, False)
    x = np.random.default_rng(1).standard_normal(env.observation_space.shape[0])
    perms = {key(g): observation_permutation(layout, topo, g) for g in group}
    for g, h in itertools.product(group, repeat=2):
        ig, sg = perms[key(g)]
        ih, sh = perms[key(h)]
        i_gh, s_gh = perms[key(compose(g, h))]
        np.testing.assert_array_equal((x[ih] * sh)[ig] * sg, x[i_gh] * s_gh)  # h first, then g
    i, s = perms[key(group[0])]
    np.testing.assert_array_equal(i, np.arange(len(x)))
    np.testing.assert_array_equal(s, 1.0)
    env.close()


def test_stacked_permutations_batched_use():
    env = gym.make(ENV_OF["six_bar_paired"], obs_mode="sensors")
    oi, os_, ai, as_ = stacked_permutations(env)
    d, m = env.observation_space.shape[0], env.action_space.shape[0]
    assert oi.shape == os_.shape == (12, d) and ai.shape == as_.shape == (12, m)
    rng = np.random.default_rng(2)
    obs, act, g = rng.standard_normal((5, d)), rng.standard_normal((5, m)), rng.integers(12, size=5)
    batched_obs = np.take_along_axis(obs, oi[g], 1) * os_[g]
    batched_act = np.take_along_axis(act, ai[g], 1) * as_[g]
    group = symmetry_group(env.unwrapped.topology)
    for b in range(5):
        i, s = observation_permutation(env.unwrapped.obs_layout(), env.unwrapped.topology, group[g[b]])
        np.testing.assert_array_equal(batched_obs[b], obs[b, i] * s)
        i, s = action_permutation(group[g[b]])
        np.testing.assert_array_equal(batched_act[b], act[b, i] * s)
    env.close()


# --- MuJoCo equivariance --------------------------------------------------------------------
FLIP = np.array([0.0, 1.0, 0.0, 0.0])  # 180 deg about the local x axis: local z -> -z


def relabeled_state(env, sym):
    """(qpos, qvel, qacc_warmstart, act) of the same physical world with the labels renamed."""
    m, d, ph, topo = env.model, env.data, env.physics, env.topology
    qpos, qvel, warm = d.qpos.copy(), d.qvel.copy(), d.qacc_warmstart.copy()
    new_qpos, new_qvel, new_warm = qpos.copy(), qvel.copy(), warm.copy()

    def adr(body):
        j = m.body_jntadr[body]
        return m.jnt_qposadr[j], m.jnt_dofadr[j]

    for k, body in enumerate(ph.rod_bodies):
        (qa, va), (qb, vb) = adr(body), adr(ph.rod_bodies[sym.rod_perm[k]])
        new_qpos[qb : qb + 7] = qpos[qa : qa + 7]
        new_qvel[vb : vb + 6], new_warm[vb : vb + 6] = qvel[va : va + 6], warm[va : va + 6]
        if sym.rod_sign[k] < 0:
            mujoco.mju_mulQuat(new_qpos[qb + 3 : qb + 7], qpos[qa + 3 : qa + 7], FLIP)
            new_qvel[vb + 3 : vb + 6] *= [1, -1, -1]  # local-frame angular velocity
            new_warm[vb + 3 : vb + 6] *= [1, -1, -1]
    if ph.payload is not None:  # the sphere turns so its cable sites follow the renaming
        qa, va = adr(ph.payload)
        q_rt = np.zeros(4)
        mujoco.mju_mat2Quat(q_rt, sym.rotation.T.ravel())
        mujoco.mju_mulQuat(new_qpos[qa + 3 : qa + 7], qpos[qa + 3 : qa + 7], q_rt)
        new_qvel[va + 3 : va + 6] = sym.rotation @ qvel[va + 3 : va + 6]
        new_warm[va + 3 : va + 6] = sym.rotation @ warm[va + 3 : va + 6]
    actuated = topo.actuated_cables
    slot = np.full(topo.n_cables, -1)
    slot[actuated] = np.arange(len(actuated))
    new_act = np.empty_like(d.act)
    new_act[slot[sym.cable_perm[actuated]]] = d.act
    return new_qpos, new_qvel, new_warm, new_act


def set_state(env, state):
    d = env.data
    d.qpos[:], d.qvel[:], d.qacc_warmstart[:], d.act[:] = state
    mujoco.mj_forward(env.model, d)


def state_of(env):
    d = env.data
    return d.qpos.copy(), d.qvel.copy(), d.qacc_warmstart.copy(), d.act.copy()


@pytest.mark.parametrize("variant", VARIANTS)
def test_relabeled_simulation_is_equivariant(variant):
    make = lambda **kw: gym.make(ENV_OF[variant], **kw).unwrapped  # noqa: E731
    a_env, b_env, sensors = make(), make(), make(obs_mode="sensors")
    for e in (a_env, b_env, sensors):
        e.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(20):  # a generic deformed, moving state in ground contact
        a_env.step(rng.uniform(-1, 1, a_env.action_space.shape))
    start = state_of(a_env)
    assert np.abs(start[1]).max() > 0.05 and a_env.data.ncon > 0
    group = symmetry_group(a_env.topology, proper_only=False)
    layout_a, layout_s = a_env.obs_layout(), sensors.obs_layout()
    n_nodes = a_env.topology.n_nodes
    for g in group[1:]:
        set_state(a_env, start)
        set_state(b_env, relabeled_state(a_env, g))
        idx, sign = observation_permutation(layout_a, a_env.topology, g)
        obs_a, obs_b = a_env._get_obs(), b_env._get_obs()
        np.testing.assert_allclose(obs_b, obs_a[idx] * sign, rtol=0, atol=1e-9)
        assert np.abs(obs_b - obs_a).max() > 1e-3  # the relabeling is not trivial
        idx_s, sign_s = observation_permutation(layout_s, sensors.topology, g)
        set_state(sensors, start)
        obs_sa = sensors._get_obs()
        set_state(sensors, relabeled_state(a_env, g))
        np.testing.assert_allclose(sensors._get_obs(), obs_sa[idx_s] * sign_s, rtol=0, atol=1e-9)

        act_idx, act_sign = action_permutation(g)
        for _ in range(10):
            u = rng.uniform(-1, 1, a_env.action_space.shape)
            obs_a = a_env.step(u)[0]
            obs_b = b_env.step(u[act_idx] * act_sign)[0]
        np.testing.assert_allclose(
            b_env.physics.node_positions()[g.node_perm], a_env.physics.node_positions(), rtol=0, atol=1e-9
        )
        moved = np.abs(b_env.physics.node_positions() - a_env.physics.node_positions()).max()
        assert moved > 1e-2
        np.testing.assert_allclose(obs_b, obs_a[idx] * sign, rtol=0, atol=1e-8)
        assert np.abs(obs_b[: 6 * n_nodes] - obs_a[: 6 * n_nodes]).max() > 1e-3
    for e in (a_env, b_env, sensors):
        e.close()
