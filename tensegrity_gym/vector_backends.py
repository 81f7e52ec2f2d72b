"""The registered ``vector_entry_point``: ``gym.make_vec(id, vectorization_mode="vector_entry_point",
backend=...)`` builds the vector env of a backend.

``backend="c"`` (default): :class:`~tensegrity_gym.vector.TensegrityVectorEnv`, N envs stepped in C
threads; ``backend="warp"``: :class:`~tensegrity_gym.warp_backend.WarpTensegrityVectorEnv`, N MuJoCo Warp
worlds with torch on a device. A factory, rather than ``TensegrityVectorEnv.__new__`` returning another
class, so that the C vector env never imports the Warp one, which builds on it (no import circle).
"""

from __future__ import annotations

from typing import Any

BACKENDS = ("c", "warp")


def make_vector_env(num_envs: int = 1, backend: str = "c", **kwargs: Any) -> Any:
    """The ``backend``'s vector env of ``num_envs`` envs; ``kwargs`` as that class takes them."""
    if backend == "c":
        from .vector import TensegrityVectorEnv

        return TensegrityVectorEnv(num_envs=num_envs, **kwargs)
    if backend == "warp":
        from .warp_backend import WarpTensegrityVectorEnv

        return WarpTensegrityVectorEnv(num_envs=num_envs, **kwargs)
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
