"""tensegrity_gym.vector_backends: the registered vector entry point."""

from __future__ import annotations

import gymnasium as gym
import pytest


def test_the_vector_entry_point_picks_the_backend_and_names_a_wrong_one():
    import tensegrity_gym  # noqa: F401
    from tensegrity_gym.vector import TensegrityVectorEnv

    kwargs = {"num_envs": 2, "vectorization_mode": "vector_entry_point"}
    envs = gym.make_vec("Tensegrity/SixBar-v0", **kwargs)
    assert isinstance(envs, TensegrityVectorEnv) and envs.num_envs == 2
    envs.close()
    with pytest.raises(ValueError, match=r"backend must be one of \('c', 'warp'\), got 'cuda'"):
        gym.make_vec("Tensegrity/SixBar-v0", backend="cuda", **kwargs)
