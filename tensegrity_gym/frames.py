"""The frame observations are written in: the world's, or the command's (for learning).

``obs_frame="world"`` (default): world-frame vectors, absolute rest lengths in the state, the command
as a world x-y unit vector. ``obs_frame="command"``: every world-frame 3-vector (node positions and
velocities, payload, rod vectors) turned about z so that the command points along +x, the state's
rest / rod lengths as deviations from neutral (m), and the command slot holding (1, 0). The heading
and the robot's yaw then drop out of the observation: a policy does not have to learn the
yaw-equivariance of the task (issue 28), and one network serves every heading. The layout
(:meth:`TensegrityEnv.obs_layout`) is the same in both frames.
"""

from __future__ import annotations

import numpy as np

OBS_FRAMES = ("world", "command")
VECTOR_PARTS = ("rod_vectors", "node_positions", "node_velocities", "payload_position", "payload_velocity")
LENGTH_PARTS = ("rest_lengths", "rod_lengths")  # the state's act, in act order


class CommandFrame:
    """Rewrites observations of one ``layout`` into the command frame, in place (one or a batch, same bits).

    Args:
        layout: the observation's layout (name -> slice).
        neutral: (A,) neutral ``act`` (m), subtracted from the state's rest / rod lengths.
    """

    def __init__(self, layout: dict[str, slice], neutral: np.ndarray) -> None:
        self._vectors = [layout[name] for name in VECTOR_PARTS if name in layout]
        lengths = [layout[name] for name in LENGTH_PARTS if name in layout]
        self._lengths = slice(lengths[0].start, lengths[-1].stop) if lengths else None
        self._neutral = np.asarray(neutral, dtype=float)
        self._command = layout["command"]

    def apply(self, obs: np.ndarray, command: np.ndarray) -> np.ndarray:
        """``obs`` (..., d) in the frame of ``command`` (..., 2), a world x-y unit vector; returns ``obs``."""
        c, s = command[..., 0:1], command[..., 1:2]
        for sl in self._vectors:
            x = obs[..., sl.start : sl.stop : 3].copy()
            y = obs[..., sl.start + 1 : sl.stop : 3]
            sx = s * x
            obs[..., sl.start : sl.stop : 3] = c * x + s * y
            y *= c
            y -= sx  # -s x + c y
        if self._lengths is not None:
            obs[..., self._lengths] -= self._neutral
        obs[..., self._command] = (1.0, 0.0)
        return obs
