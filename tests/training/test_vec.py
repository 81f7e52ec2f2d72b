"""training.vec.NativeVecEnv: per-env info dicts as SB3's own vector envs give them (keys, values, types)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from training.vec import make_train_env  # noqa: E402

SIXBAR = "Tensegrity/SixBar-v0"


def test_infos_have_the_single_env_types_and_sb3_keys():
    kwargs = {"max_episode_steps": 12}
    native, dummy = (make_train_env(SIXBAR, 2, 3, vec, kwargs) for vec in ("native", "dummy"))
    native.reset(), dummy.reset()
    rng, ends = np.random.default_rng(1), 0
    for t in range(13):
        action = rng.uniform(-1, 1, (2, 24))
        (obs_n, _, done_n, infos_n), (obs_d, _, done_d, infos_d) = native.step(action), dummy.step(action)
        assert np.array_equal(done_n, done_d) and np.array_equal(obs_n, obs_d)
        for info_n, info_d in zip(infos_n, infos_d, strict=True):
            assert info_n.keys() == info_d.keys(), t
            for k in info_n.keys() - {"episode"}:
                # Python float / bool / int for scalars, float64 arrays for vectors, as the single env's info
                assert type(info_n[k]) is type(info_d[k]), (t, k, type(info_n[k]), type(info_d[k]))
                assert np.array_equal(info_n[k], info_d[k]), (t, k)
        if done_n.any():
            ends += 1
            assert all(info["TimeLimit.truncated"] and "terminal_observation" in info for info in infos_n)
            assert not np.array_equal(obs_n[0], infos_n[0]["terminal_observation"])  # obs: the next episode's
    assert ends == 1  # the 12-step episodes of both envs end on step 12, truncated
    native.close(), dummy.close()


def test_train_rl_vec_choices_are_the_vec_kinds_make_train_env_builds():
    from training import rl, vec

    assert rl.VEC_KINDS == ("native", *vec.VEC_ENV_CLASSES)
    with pytest.raises(ValueError, match="vec must be one of"):
        vec.make_train_env("Tensegrity/SixBar-v0", 1, 0, vec="ray")
