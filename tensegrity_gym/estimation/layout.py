"""A point-mass state estimate in the env's ``obs_mode="state"`` layout, for state policies.

``[node positions relative to the centre of mass (3N), node velocities (3N), (payload position
relative to the CoM (3), payload velocity (3)), rest lengths of the actuated cables (A), command (2)]``,
as :meth:`TensegrityEnv.obs_layout("state") <tensegrity_gym.envs.tensegrity.TensegrityEnv.obs_layout>`.
The centre of mass is the point-mass model's (rod mass split between the two nodes): the env's
for straight rods; for the bent rods of ``center_payload`` it lies on the chords, a few mm from
MuJoCo's.
"""

from __future__ import annotations

import numpy as np


def state_observation(model, x: np.ndarray, command: np.ndarray) -> np.ndarray:
    """State observation (3N + 3N [+ 6] + A + 2,) of the point-mass state ``x`` (nx,) and ``command`` (2,)."""
    n = model.topology.n_nodes
    p, v = model.positions(x), model.velocities(x)
    com = model.com_position(x)[0]
    parts = [(p[:n] - com).ravel(), v[:n].ravel()]
    if model.n_points > n:  # the payload
        parts += [p[n] - com, v[n]]
    parts += [model.rest_lengths(x)[0], np.asarray(command, dtype=float)]
    return np.concatenate(parts)


__all__ = ["state_observation"]
