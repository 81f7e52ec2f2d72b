import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

import tensegrity_gym  # noqa: E402,F401  (registers the envs)

ENV_IDS = list(tensegrity_gym.ENV_IDS)


@pytest.fixture(params=ENV_IDS)
def env_id(request) -> str:
    return request.param
