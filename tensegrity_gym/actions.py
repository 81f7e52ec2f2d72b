"""What an action means: a motor rate (the thesis's interface) or a target shape tracked at full speed.

``action_mode="velocity"`` (default): each action is a motor's rate, a fraction of its maximum speed.
``action_mode="target"``: each action ``a`` in [-1, 1] is where the motor should be, the neutral
shape at 0: the motor's travel ``q`` (seconds at full speed; ``act - neutral = ctrl_map @ q``) is
driven toward ``target_scale * a * reach``, ``reach`` the neutral length it drives over its speed,
at full speed, i.e. the rate ``clip((target - q) / dt, -1, 1)`` for one control step ``dt``. For one
cable per motor that is a rest length of ``neutral * (1 + target_scale * a)`` (within the bounds);
paired motors move in motor space (one cable lengthens, its partner shortens); the rod-actuated
robot's targets are rod lengths. Standing still is a zero action in either mode; in target mode,
random actions only wobble the shape around neutral instead of integrating into a drift
(issue 28's diagnosis: with rates, exploration noise integrates into collapses).
"""

from __future__ import annotations

import numpy as np

ACTION_MODES = ("velocity", "target")


class TargetTracking:
    """Motor targets -> motor rates, for one env or a batch (the same bits either way).

    Args:
        ctrl_map: (A, M) motor rate map (m/s of each ``act`` element per unit motor input).
        neutral: (A,) neutral ``act`` (rest lengths / rod lengths, m).
        scale: ``target_scale``, the travel of a full action as a fraction of the neutral length.
        dt: control step (s).
    """

    def __init__(self, ctrl_map: np.ndarray, neutral: np.ndarray, scale: float, dt: float) -> None:
        travel = np.linalg.pinv(ctrl_map)  # (M, A): act deviation (m) -> motor travel (s at full speed)
        reach = np.linalg.pinv(np.abs(ctrl_map)) @ neutral  # (M,): a motor's neutral length over its speed (s)
        # Every act element belongs to one motor (true of every variant): the travel is a sum of at most K
        # terms per motor, gathered and added element-wise in a fixed order (a matmul's rounding could
        # depend on the batch size, and the vector env must give the single env's bits).
        used = np.abs(travel) > 1e-12 * np.abs(travel).max()
        k = int(used.sum(axis=1).max())
        self._index = np.zeros((len(travel), k), dtype=int)
        self._weight = np.zeros((len(travel), k))
        for i, row in enumerate(used):
            cols = np.flatnonzero(row)
            self._index[i, : len(cols)], self._weight[i, : len(cols)] = cols, travel[i, cols]
        self._neutral = np.asarray(neutral, dtype=float)
        self._target_per_action = scale * reach / dt  # the target travel of a = 1, in rate units (1/dt)
        self._inv_dt = 1.0 / dt

    def rates(self, targets: np.ndarray, act: np.ndarray) -> np.ndarray:
        """(..., M) motor rates in [-1, 1] that drive the motors from ``act`` (..., A) toward ``targets``
        (..., M) in [-1, 1] within one control step (at full speed while farther)."""
        dev = act - self._neutral
        terms = dev[..., self._index] * self._weight  # (..., M, K)
        travel = terms[..., 0].copy()
        for j in range(1, terms.shape[-1]):
            travel += terms[..., j]
        rate = targets * self._target_per_action
        rate -= travel * self._inv_dt
        return np.clip(rate, -1.0, 1.0, out=rate)
