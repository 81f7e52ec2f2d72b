"""tensegrity-gym: Gymnasium environments for cable-driven tensegrity robots on MuJoCo.

Importing the package registers the environments under the ``Tensegrity`` namespace.
"""

from gymnasium.envs.registration import register, registry

from . import rendering

# MUJOCO_GL=osmesa without libOSMesa breaks `import mujoco` itself (an AttributeError deep in
# PyOpenGL): say which package is missing before anything imports mujoco.
rendering.check_backend(("osmesa",))

__version__ = "0.1.0"

ENV_IDS = {
    "Tensegrity/SixBar-v0": {"variant": "six_bar"},
    "Tensegrity/SixBarPaired-v0": {"variant": "six_bar_paired"},
    "Tensegrity/SixBarUnderactuated-v0": {"variant": "six_bar_underactuated"},
    "Tensegrity/CenterPayload-v0": {"variant": "center_payload", "preset": "center_payload"},
    "Tensegrity/SixBarRodActuated-v0": {"variant": "six_bar_rod_actuated", "preset": "rod_actuated"},
}

for _id, _kwargs in ENV_IDS.items():
    if _id not in registry:
        register(
            id=_id,
            entry_point="tensegrity_gym.envs.tensegrity:TensegrityEnv",
            vector_entry_point="tensegrity_gym.vector_backends:make_vector_env",
            max_episode_steps=1000,
            kwargs=_kwargs,
        )

__all__ = ["ENV_IDS", "__version__"]
