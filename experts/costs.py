"""The rolling cost (thesis eqs. 4.18-4.24): roll fast along the command, stay spherical.

Per knot k (discounted by ``discount**k``):

    l = - w_velocity * command . v_com,xy            (reward the CoM velocity along the command)
        + w_shape  * sum (rest - neutral)^2          (stay near the neutral, spherical pose)
        + w_height * max(0, h_min - z_com)^2         (never collapse below h_min: roll, don't crawl)
        + w_input  * sum u^2                         (small motor inputs)

Every term is built from the model's features (``com_velocity``, ``com_position``,
``rest_lengths``) and their Jacobians, so the same cost serves the point-mass and the MuJoCo
models. Second derivatives are Gauss-Newton (feature Jacobians only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ilqr import StageCost


@dataclass
class RollingWeights:
    velocity: float = 1.0  # per m/s along the command
    shape: float = 5.0  # per m^2 of rest-length deviation, summed over actuated cables
    height: float = 2000.0  # per m^2 below the minimum CoM height
    input: float = 1e-3  # per (fraction of max speed)^2, summed over motors
    discount: float = 1.0  # psi in eq. 4.4a


class RollingCost:
    """Rolling cost over a horizon for a model with CoM and rest-length features.

    Args:
        model: a :class:`tensegrity_gym.dynamics.DynamicsModel`.
        neutral: (A,) neutral rest lengths of the actuated cables (m).
        min_height: CoM height (m) below which the height penalty acts.
        weights: term weights.
    """

    def __init__(self, model, neutral: np.ndarray, min_height: float, weights: RollingWeights | None = None) -> None:
        self.model = model
        self.neutral = np.asarray(neutral, dtype=float)
        self.min_height = float(min_height)
        self.w = weights or RollingWeights()
        self.command = np.array([1.0, 0.0])

    def _state_terms(self, x: np.ndarray, scale: float) -> tuple[float, np.ndarray, np.ndarray]:
        w = self.w
        v, Jv = self.model.com_velocity(x)
        c, Jc = self.model.com_position(x)
        r, Jr = self.model.rest_lengths(x)
        g = -w.velocity * (self.command @ Jv[:2])
        l = -w.velocity * float(self.command @ v[:2])
        d = r - self.neutral
        l += w.shape * float(d @ d)
        g = g + 2 * w.shape * (d @ Jr)
        H = 2 * w.shape * (Jr.T @ Jr)
        below = self.min_height - c[2]
        if below > 0:
            l += w.height * below**2
            g = g - 2 * w.height * below * Jc[2]
            H = H + 2 * w.height * np.outer(Jc[2], Jc[2])
        return scale * l, scale * g, scale * H

    def stage(self, x: np.ndarray, u: np.ndarray, k: int) -> StageCost:
        scale = self.w.discount**k
        l, lx, lxx = self._state_terms(x, scale)
        wu = scale * self.w.input
        nu = len(u)
        return StageCost(
            l=l + wu * float(u @ u),
            lx=lx,
            lu=2 * wu * u,
            lxx=lxx,
            luu=2 * wu * np.eye(nu),
            lux=np.zeros((nu, len(lx))),
        )

    def terminal(self, x: np.ndarray, k: int | None = None) -> tuple[float, np.ndarray, np.ndarray]:
        return self._state_terms(x, self.w.discount ** (k or 0))
