"""Tests of tensegrity_gym.wrappers: sensor noise, state estimation, domain randomisation, discrete actions."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tensegrity_gym  # noqa: F401  (registers the envs)
from tensegrity_gym.wrappers import (
    DISTURBANCE_INFO_KEY,
    ActuatorDisturbance,
    DiscreteActions,
    DomainRandomization,
    SensorNoise,
    StateEstimate,
)

N_SAMPLES = 3000
REL_TOL = 0.15  # brief: std within ~15 % of the requested one


def make(env_id: str = "Tensegrity/SixBar-v0", **kwargs) -> gym.Env:
    return gym.make(env_id, **kwargs)


def noisy_samples(wrapper: SensorNoise, clean: np.ndarray, n: int = N_SAMPLES) -> np.ndarray:
    return np.stack([wrapper.observation(clean) for _ in range(n)])


# --- SensorNoise ------------------------------------------------------------------------------
def test_sensor_noise_sensors_mode_statistics() -> None:
    env = make(obs_mode="sensors")
    clean, _ = env.reset(seed=0)
    w = SensorNoise(env)
    w.reset(seed=0)
    L = w.unwrapped.obs_layout()
    x = noisy_samples(w, clean)

    rods = x[:, L["rod_vectors"]].reshape(N_SAMPLES, -1, 3)
    true = clean[L["rod_vectors"]].reshape(-1, 3)
    np.testing.assert_allclose(np.linalg.norm(rods, axis=2), 1.0, atol=1e-12)
    # Tilt angle: two perpendicular components of std 5 deg each, so E[angle^2] = 2 sigma^2.
    cos = np.clip(np.einsum("skj,kj->sk", rods, true), -1.0, 1.0)
    angle = np.arccos(cos)
    per_axis_deg = math.degrees(math.sqrt(np.mean(angle**2) / 2))
    assert per_axis_deg == pytest.approx(5.0, rel=REL_TOL)
    # Components along a fixed perpendicular direction: zero mean, std 5 deg.
    e1 = np.cross(true, [0.0, 0.0, 1.0] if abs(true[0, 2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    tilt1 = np.degrees(np.arcsin(np.einsum("skj,kj->sk", rods, e1)))
    assert tilt1.std() == pytest.approx(5.0, rel=REL_TOL)
    assert abs(tilt1.mean()) < 0.3

    dev = x[:, L["rest_deviation"]] - clean[L["rest_deviation"]]
    assert dev.std() == pytest.approx(0.05, rel=REL_TOL)
    assert abs(dev.mean()) < 0.005
    np.testing.assert_array_equal(x[:, L["command"]], np.broadcast_to(clean[-2:], (N_SAMPLES, 2)))


def test_sensor_noise_noises_the_sensor_velocity_channel() -> None:
    env = make(obs_mode="sensors", sensor_velocities=True)
    clean, _ = env.reset(seed=0)
    w = SensorNoise(env, node_velocity=1.0)
    w.reset(seed=0)
    L = w.unwrapped.obs_layout()
    x = noisy_samples(w, clean, n=1000)
    dv = x[:, L["node_velocities"]] - clean[L["node_velocities"]]
    assert dv.shape == (1000, 36)
    assert dv.std() == pytest.approx(1.0, rel=REL_TOL)
    assert abs(dv.mean()) < 0.05
    assert x[:, L["rest_deviation"]].std(axis=0).mean() == pytest.approx(0.05, rel=REL_TOL)
    np.testing.assert_array_equal(x[:, L["command"]], np.broadcast_to(clean[-2:], (1000, 2)))
    quiet = SensorNoise(env, node_velocity=0.0)
    quiet.reset(seed=0)
    np.testing.assert_array_equal(quiet.observation(clean)[L["node_velocities"]], clean[L["node_velocities"]])


def test_sensor_noise_state_mode_statistics() -> None:
    env = make(obs_mode="state")
    clean, _ = env.reset(seed=1)
    w = SensorNoise(env, orientation_deg=5.0, rest_length=0.05, node_velocity=1.0)
    w.reset(seed=1)
    L = w.unwrapped.obs_layout()
    d = noisy_samples(w, clean) - clean
    np.testing.assert_array_equal(d[:, L["node_positions"]], 0.0)  # positions are not measured
    assert d[:, L["node_velocities"]].std() == pytest.approx(1.0, rel=REL_TOL)
    assert d[:, L["rest_lengths"]].std() == pytest.approx(0.05, rel=REL_TOL)
    np.testing.assert_array_equal(d[:, L["command"]], 0.0)
    assert L["command"].stop == clean.size == 98


def test_sensor_noise_payload_layout_and_position_option() -> None:
    env = make("Tensegrity/CenterPayload-v0")
    clean, _ = env.reset(seed=2)
    w = SensorNoise(env, node_position=0.01)
    w.reset(seed=2)
    L = w.unwrapped.obs_layout()
    parts = ["node_positions", "node_velocities", "payload_position", "payload_velocity", "rest_lengths", "command"]
    assert list(L) == parts
    d = noisy_samples(w, clean, 1000) - clean
    assert d[:, L["node_positions"]].std() == pytest.approx(0.01, rel=REL_TOL)
    assert d[:, L["payload_velocity"]].std() == pytest.approx(1.0, rel=REL_TOL)
    assert d[:, L["rest_lengths"]].std() == pytest.approx(0.05, rel=REL_TOL)
    np.testing.assert_array_equal(d[:, L["command"]], 0.0)


@pytest.mark.parametrize("obs_mode", ["state", "sensors"])
def test_sensor_noise_seeded_and_env_untouched(obs_mode: str) -> None:
    def rollout(seed: int) -> tuple[np.ndarray, np.ndarray]:
        w = SensorNoise(make(obs_mode=obs_mode))
        obs = [w.reset(seed=seed)[0]]
        acts = np.random.default_rng(0).uniform(-1, 1, (5, 24)).astype(np.float32)
        obs += [w.step(a)[0] for a in acts]
        second, info = w.reset()  # unseeded: drawn from the env's own stream
        return np.stack(obs + [second]), info["com_position"]

    a, com_a = rollout(3)
    b, com_b = rollout(3)
    c, _ = rollout(4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[0, :-2], c[0, :-2])
    # The wrapper does not consume the env's np_random: the second start pose equals the plain env's.
    plain = make(obs_mode=obs_mode)
    plain.reset(seed=3)
    for act in np.random.default_rng(0).uniform(-1, 1, (5, 24)).astype(np.float32):
        plain.step(act)
    np.testing.assert_array_equal(plain.reset()[1]["com_position"], com_a)


def test_sensor_noise_does_not_modify_env_obs() -> None:
    env = make(obs_mode="sensors")
    clean, _ = env.reset(seed=0)
    keep = clean.copy()
    w = SensorNoise(env)
    w.reset(seed=0)
    w.observation(clean)
    np.testing.assert_array_equal(clean, keep)


@pytest.mark.parametrize("name", ["orientation_deg", "rest_length", "node_velocity", "node_position"])
@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf")])
def test_sensor_noise_bad_args(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=name):
        SensorNoise(make(), **{name: value})


def test_sensor_noise_rejects_changed_observation() -> None:
    env = gym.wrappers.FlattenObservation(gym.wrappers.FrameStackObservation(make(), 2))
    with pytest.raises(ValueError, match="observation of shape"):
        SensorNoise(env)


# --- DomainRandomization ------------------------------------------------------------------------
def test_domain_randomization_bounds_consistency_and_change() -> None:
    r, s, f = 0.10, 0.20, 0.30
    env = DomainRandomization(make("Tensegrity/SixBarUnderactuated-v0"), rod_mass=r, stiffness=s, friction=f)
    m, nom = env.unwrapped.model, env.nominal
    rods = env.unwrapped.physics.rod_bodies
    actuated = env.unwrapped.topology.actuated_cables
    passive = np.setdiff1d(np.arange(m.nu), actuated)
    assert len(passive) == 18
    nominal_rest = nom["biasprm01"][passive, 0] / -nom["biasprm01"][passive, 1]
    seen = []
    for ep in range(15):
        _, info = env.reset(seed=None if ep else 0)
        fac = info["domain_randomization"]
        assert np.all(np.abs(fac["rod_mass"] - 1) <= r) and np.all(np.abs(fac["stiffness"] - 1) <= s)
        assert abs(fac["friction"] - 1) <= f
        # Values are nominal x factor (no compounding over resets).
        np.testing.assert_allclose(m.body_mass[rods], nom["body_mass"][rods] * fac["rod_mass"])
        np.testing.assert_allclose(m.body_inertia[rods], nom["body_inertia"][rods] * fac["rod_mass"][:, None])
        assert m.body_subtreemass[0] == pytest.approx(m.body_mass.sum())
        k = nom["gainprm0"][actuated] * fac["stiffness"][actuated]
        np.testing.assert_allclose(m.actuator_gainprm[actuated, 0], k)
        np.testing.assert_allclose(m.actuator_biasprm[actuated, 1], -k)
        np.testing.assert_array_equal(m.actuator_gainprm[passive, 0], 0.0)
        kp = -m.actuator_biasprm[passive, 1]
        np.testing.assert_allclose(kp, -nom["biasprm01"][passive, 1] * fac["stiffness"][passive])
        np.testing.assert_allclose(m.actuator_biasprm[passive, 0] / kp, nominal_rest)  # rest unchanged
        np.testing.assert_allclose(m.geom_friction[:, 0], nom["friction0"] * fac["friction"])
        np.testing.assert_allclose(env.unwrapped.physics.stiffness, -m.actuator_biasprm[:, 1])  # info tensions
        _, _, _, _, step_info = env.step(np.zeros(6, np.float32))
        assert sorted(step_info) == sorted(info)
        np.testing.assert_array_equal(step_info["domain_randomization"]["rod_mass"], fac["rod_mass"])
        seen.append(fac["rod_mass"])
    seen = np.array(seen)
    assert np.all(np.ptp(seen, axis=0) > 0.02)  # factors change between resets
    assert seen.min() < 1 - 0.5 * r and seen.max() > 1 + 0.5 * r  # and span the range

    env.restore_nominal()
    np.testing.assert_array_equal(m.body_mass, nom["body_mass"])
    np.testing.assert_array_equal(m.body_inertia, nom["body_inertia"])
    np.testing.assert_array_equal(m.actuator_gainprm[:, 0], nom["gainprm0"])
    np.testing.assert_array_equal(m.actuator_biasprm[:, :2], nom["biasprm01"])
    np.testing.assert_array_equal(m.geom_friction[:, 0], nom["friction0"])


def test_domain_randomization_seeded_and_zero_is_nominal() -> None:
    a = DomainRandomization(make(), stiffness=0.1, friction=0.1)
    b = DomainRandomization(make(), stiffness=0.1, friction=0.1)
    fa = [a.reset(seed=7)[1]["domain_randomization"], a.reset()[1]["domain_randomization"]]
    fb = [b.reset(seed=7)[1]["domain_randomization"], b.reset()[1]["domain_randomization"]]
    for x, y in zip(fa, fb):
        for key in x:
            np.testing.assert_array_equal(x[key], y[key])
    assert not np.array_equal(fa[0]["rod_mass"], fa[1]["rod_mass"])

    # Zero fractions: the model and the rollout are exactly the nominal ones.
    plain, zero = make(), DomainRandomization(make(), rod_mass=0.0)
    o1, _ = plain.reset(seed=5)
    o2, info = zero.reset(seed=5)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(info["domain_randomization"]["rod_mass"], 1.0)
    for act in np.random.default_rng(1).uniform(-1, 1, (20, 24)).astype(np.float32):
        o1 = plain.step(act)[0]
        o2 = zero.step(act)[0]
    np.testing.assert_array_equal(o1, o2)


@pytest.mark.parametrize("name", ["rod_mass", "stiffness", "friction"])
@pytest.mark.parametrize("value", [-0.01, 1.0, 1.5, float("nan")])
def test_domain_randomization_bad_args(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=rf"{name} must be a fraction in \[0, 1\)"):
        DomainRandomization(make(), **{name: value})


def test_domain_randomization_vector_env_info() -> None:
    venv = gym.vector.SyncVectorEnv([lambda: DomainRandomization(make()) for _ in range(2)])
    _, info = venv.reset(seed=0)
    assert info["domain_randomization"]["rod_mass"].shape == (2, 6)
    _, _, _, _, info_step = venv.step(venv.action_space.sample())
    assert set(info_step) == set(info)
    venv.close()


# --- DiscreteActions -----------------------------------------------------------------------------
def test_discrete_actions_mapping() -> None:
    env = DiscreteActions(make("Tensegrity/SixBarPaired-v0"))
    assert env.action_space == gym.spaces.MultiDiscrete([3] * 12)
    idx = np.array([0, 1, 2] * 4)
    a = env.action(idx)
    assert a.dtype == np.float32
    np.testing.assert_array_equal(a, np.array([-1.0, 0.0, 1.0] * 4, dtype=np.float32))
    np.testing.assert_array_equal(env.action([2] * 12), np.ones(12))
    np.testing.assert_array_equal(env.to_indices(a), idx)
    np.testing.assert_array_equal(env.to_indices(np.linspace(-1, 1, 12)), [0, 0, 0, 1, 1, 1, 1, 1, 1, 2, 2, 2])

    env.reset(seed=0)
    env.step(idx)
    base = env.unwrapped
    expected = base.topology.actuation[base.topology.actuated_cables] @ a * base.params.max_cable_speed
    np.testing.assert_allclose(base.data.ctrl[base.topology.actuated_cables], expected)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.ones(11, dtype=int), "shape"),
        (np.ones((1, 12), dtype=int), "shape"),
        (np.ones(12), "integer"),
        (np.full(12, 3), r"\{0, 1, 2\}"),
        (np.full(12, -1), r"\{0, 1, 2\}"),
    ],
)
def test_discrete_actions_reject_bad_input(bad: np.ndarray, match: str) -> None:
    env = DiscreteActions(make("Tensegrity/SixBarPaired-v0"))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(bad)


def test_discrete_actions_needs_unit_box() -> None:
    with pytest.raises(ValueError, match="contains"):
        DiscreteActions(gym.wrappers.RescaleAction(make(), np.float32(-0.5), np.float32(0.5)))
    with pytest.raises(ValueError, match="1-D Box"):
        DiscreteActions(DiscreteActions(make()))


# --- Gymnasium API ---------------------------------------------------------------------------------
@pytest.mark.parametrize("obs_mode", ["state", "sensors"])
def test_check_env_on_wrapped(obs_mode: str) -> None:
    base = make(obs_mode=obs_mode).unwrapped
    env = DiscreteActions(SensorNoise(DomainRandomization(base, rod_mass=0.1, stiffness=0.1, friction=0.1)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, step_info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and isinstance(reward, float)
    assert set(step_info) == set(info)


def test_sensor_noise_on_both_observations_noises_each_like_its_own_mode() -> None:
    both = SensorNoise(gym.make("Tensegrity/SixBar-v0", obs_mode="both"))
    obs, _ = both.reset(seed=0)
    clean = both.unwrapped._get_obs()
    assert set(obs) == {"state", "sensors"} and both.observation_space.contains(obs)
    L = both.unwrapped.obs_layout("sensors")
    rods = obs["sensors"][L["rod_vectors"]].reshape(-1, 3)
    np.testing.assert_allclose(np.linalg.norm(rods, axis=1), 1.0)
    assert not np.allclose(rods, clean["sensors"][L["rod_vectors"]].reshape(-1, 3))
    S = both.unwrapped.obs_layout("state")
    np.testing.assert_array_equal(obs["state"][S["node_positions"]], clean["state"][S["node_positions"]])
    assert not np.allclose(obs["state"][S["node_velocities"]], clean["state"][S["node_velocities"]])
    sensors_only = SensorNoise(gym.make("Tensegrity/SixBar-v0", obs_mode="both"), noised=("sensors",))
    obs2, _ = sensors_only.reset(seed=0)
    np.testing.assert_array_equal(obs2["state"], sensors_only.unwrapped._get_obs()["state"])
    np.testing.assert_array_equal(obs2["sensors"], obs["sensors"])  # the same noise stream on the sensors
    with pytest.raises(ValueError, match="noised must be a subset"):
        SensorNoise(gym.make("Tensegrity/SixBar-v0", obs_mode="both"), noised=("gps",))


# --- StateEstimate ---------------------------------------------------------------------------------
def sensor_env(**kwargs) -> gym.Env:
    return make(obs_mode="sensors", sensor_velocities=True, **kwargs)


def test_state_estimate_has_the_state_space_and_the_true_state_in_info() -> None:
    env = StateEstimate(SensorNoise(sensor_env()), "ukf")
    state_env = make(obs_mode="state")
    assert env.observation_space == state_env.observation_space
    assert env.state_layout == state_env.unwrapped.obs_layout("state")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=3)
    truth, _ = state_env.reset(seed=3)
    assert env.observation_space.contains(obs) and obs.dtype == np.float64
    np.testing.assert_array_equal(info["true_state"], truth)  # the same seeded start, from the simulator
    L = env.state_layout
    np.testing.assert_array_equal(obs[L["command"]], truth[L["command"]])
    # the rest pose fitted to noisy rod vectors: node positions about the CoM within a few cm
    assert np.abs(obs[L["node_positions"]] - truth[L["node_positions"]]).max() < 0.05
    for _ in range(5):
        obs, reward, terminated, truncated, step_info = env.step(np.zeros(env.action_space.shape, np.float32))
        assert env.observation_space.contains(obs) and np.isfinite(obs).all()
        assert set(step_info) == set(info) and step_info["true_state"].shape == obs.shape
    assert env.estimator.steps == 5


def test_state_estimate_is_deterministic_under_seeded_noise() -> None:
    def rollout(seed: int) -> np.ndarray:
        env = StateEstimate(SensorNoise(sensor_env()), "ekf")
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for k in range(4):
            out.append(env.step(np.full(env.action_space.shape, 0.3 * (-1) ** k, np.float32))[0])
        return np.array(out)

    a, b = rollout(7), rollout(7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, rollout(8))


def test_state_estimate_takes_an_estimator_object_and_checks_its_input() -> None:
    from tensegrity_gym.estimation import make_estimator

    base = sensor_env()
    est = make_estimator("ekf", base, accel_std=3.0)
    env = StateEstimate(base, est)
    assert env.estimator is est
    with pytest.raises(ValueError, match="apply to an estimator given by name"):
        StateEstimate(sensor_env(), est, accel_std=1.0)
    with pytest.raises(ValueError, match="lacks"):
        StateEstimate(sensor_env(), object())
    with pytest.raises(ValueError, match="needs a sensor observation"):
        StateEstimate(make(obs_mode="state"))
    with pytest.raises(ValueError, match="sensor_velocities=True"):
        StateEstimate(make(obs_mode="sensors"))
    with pytest.raises(ValueError, match="expects the env's own sensor observation"):
        StateEstimate(StateEstimate(sensor_env()))


# --- ActuatorDisturbance ----------------------------------------------------------------------
def disturbances(w: ActuatorDisturbance, n_steps: int, seed: int = 0) -> np.ndarray:
    w.reset(seed=seed)
    zero = np.zeros(w.action_space.shape)
    return np.stack([w.step(zero)[4][DISTURBANCE_INFO_KEY] for _ in range(n_steps)])


def test_actuator_disturbance_white_and_smooth_statistics() -> None:
    white = disturbances(ActuatorDisturbance(make(), magnitude=0.1), 300)  # (300, 24)
    assert white.shape == (300, 24) and np.abs(white).max() <= 0.1
    assert abs(white.std() - 0.1 / math.sqrt(3)) < 0.004 and abs(white.mean()) < 0.003
    lag1 = np.mean([np.corrcoef(white[:-1, i], white[1:, i])[0, 1] for i in range(24)])
    assert abs(lag1) < 0.05
    smooth = disturbances(ActuatorDisturbance(make(), magnitude=0.1, mode="smooth", time_constant=0.5), 300)
    assert np.abs(smooth).max() <= 0.1 and np.abs(smooth).max() > 0.05
    lag1 = np.mean([np.corrcoef(smooth[:-1, i], smooth[1:, i])[0, 1] for i in range(24)])
    assert lag1 > 0.9  # exp(-0.01 / 0.5) = 0.98 before the clip
    assert np.abs(np.diff(smooth, axis=0)).max() < 0.1 * 0.5  # slowly varying


def test_actuator_disturbance_is_applied_and_recorded() -> None:
    env = make()
    w = ActuatorDisturbance(env, magnitude=0.1, mode=lambda env, obs: np.r_[0.5, -0.05, np.zeros(22)])
    _, info = w.reset(seed=0)
    np.testing.assert_array_equal(info[DISTURBANCE_INFO_KEY], np.zeros(24))
    base = env.unwrapped
    act0 = base.data.act.copy()
    info = w.step(np.zeros(24))[4]
    expected = np.r_[0.1, -0.05, np.zeros(22)]  # clipped to the bound
    np.testing.assert_allclose(info[DISTURBANCE_INFO_KEY], expected)
    np.testing.assert_allclose(base.actuator_disturbance, expected)
    vmax, dt = base.params.max_cable_speed, base.dt
    np.testing.assert_allclose((base.data.act - act0)[:2], expected[:2] * vmax * dt, rtol=1e-6)
    np.testing.assert_allclose((base.data.act - act0)[2:], 0.0, atol=1e-12)
    seen = []
    w2 = ActuatorDisturbance(make(), mode=lambda env, obs: seen.append(obs.copy()) or 0.02)
    obs0, _ = w2.reset(seed=1)
    obs1 = w2.step(np.zeros(24))[0]
    np.testing.assert_allclose(w2.step(np.zeros(24))[4][DISTURBANCE_INFO_KEY], 0.02)
    np.testing.assert_array_equal(seen[0], obs0)  # the callable sees the observation the agent saw
    np.testing.assert_array_equal(seen[1], obs1)
    w.close()
    np.testing.assert_array_equal(base.actuator_disturbance, 0.0)


def test_actuator_disturbance_seeded_and_env_untouched() -> None:
    a = disturbances(ActuatorDisturbance(make(), mode="smooth"), 20, seed=5)
    b = disturbances(ActuatorDisturbance(make(), mode="smooth"), 20, seed=5)
    c = disturbances(ActuatorDisturbance(make(), mode="smooth"), 20, seed=6)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    plain, wrapped = make(), ActuatorDisturbance(make(), magnitude=0.0)
    np.testing.assert_array_equal(plain.reset(seed=3)[0], wrapped.reset(seed=3)[0])  # env's own draws
    act = np.full(24, 0.3)
    np.testing.assert_array_equal(plain.step(act)[0], wrapped.step(act)[0])  # magnitude 0: no effect


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"magnitude": -0.1}, "magnitude must be a fraction"),
        ({"magnitude": 1.5}, "magnitude must be a fraction"),
        ({"magnitude": math.nan}, "magnitude must be a fraction"),
        ({"magnitude": "big"}, "magnitude must be a fraction"),
        ({"mode": "pink"}, "mode must be one of"),
        ({"mode": 3}, "mode must be one of"),
        ({"mode": "smooth", "time_constant": 0.0}, "time_constant must be"),
    ],
)
def test_actuator_disturbance_bad_args(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ActuatorDisturbance(make(), **kwargs)


def test_actuator_disturbance_bad_callable_output() -> None:
    w = ActuatorDisturbance(make(), mode=lambda env, obs: np.zeros(3))
    w.reset(seed=0)
    with pytest.raises(ValueError, match="mode callable must return"):
        w.step(np.zeros(24))


def test_actuator_faults_act_from_at_step_and_are_recorded():
    from tensegrity_gym.wrappers import ActuatorFaults

    env = ActuatorFaults(gym.make("Tensegrity/SixBar-v0"), stuck=[0], slow={1: 0.5}, snapped=[5], at_step=2)
    _, info = env.reset(seed=0)
    assert info["faults"] == {"stuck": [], "slow": {}, "snapped": []}
    u = env.unwrapped
    for _ in range(2):
        _, _, _, _, info = env.step(np.ones(24))
    assert info["faults"]["stuck"] == []  # steps 0 and 1 intact
    act = u.data.act.copy()
    _, _, _, _, info = env.step(np.ones(24))
    assert info["faults"] == {"stuck": [0], "slow": {1: 0.5}, "snapped": [5]}
    moved = (u.data.act - act) / (u.params.max_cable_speed * u.dt)
    np.testing.assert_allclose(moved[:3], [0.0, 0.5, 1.0], atol=1e-9)
    assert info["cable_tensions"][5] == 0.0
    _, info = env.reset(seed=1)  # intact again until at_step
    assert u.faults["snapped"] == [] and info["faults"]["snapped"] == []


def test_actuator_faults_random_draws_are_seeded():
    from tensegrity_gym.wrappers import ActuatorFaults

    env = ActuatorFaults(gym.make("Tensegrity/SixBar-v0"), random_k={"stuck": 4, "snapped": 1})
    _, a = env.reset(seed=3)
    _, b = env.reset(seed=3)
    _, c = env.reset(seed=4)
    assert a["faults"] == b["faults"] and len(a["faults"]["stuck"]) == 4 and len(a["faults"]["snapped"]) == 1
    assert a["faults"] != c["faults"]
    _, info = ActuatorFaults(gym.make("Tensegrity/SixBar-v0"), random_k=2).reset(seed=0)
    assert len(info["faults"]["stuck"]) == 2 and info["faults"]["snapped"] == []


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"stuck": [24]}, r"stuck indices must be integers in \[0, 23\]"),
        ({"snapped": [-1]}, r"snapped indices must be integers in \[0, 23\]"),
        ({"slow": {0: 2.0}}, r"slow\[0\] must be a speed fraction"),
        ({"at_step": -1}, "at_step must be an integer >= 0"),
        ({"random_k": {"broken": 1}}, "random_k keys must be 'stuck' or 'snapped'"),
        ({"random_k": {"stuck": 30}}, r"random_k\['stuck'\] must be an integer in \[0, 24\]"),
        ({"random_k": 1.5}, "random_k must be None, an int or a dict"),
        ({"stuck": 3}, r"stuck must be a sequence of distinct motor indices in \[0, 23\], got 3"),
        ({"snapped": 5}, r"snapped must be a sequence of distinct cable indices in \[0, 23\], got 5"),
        ({"slow": [1]}, r"slow must be None or a dict \{motor index: speed fraction in \[0, 1\]\}"),
        ({"stuck": [2, 2]}, r"stuck indices must be distinct, got \[2, 2\]"),
    ],
)
def test_actuator_faults_bad_arguments(kwargs, match):
    from tensegrity_gym.wrappers import ActuatorFaults

    with pytest.raises(ValueError, match=match):
        ActuatorFaults(gym.make("Tensegrity/SixBar-v0"), **kwargs)
