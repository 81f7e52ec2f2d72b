"""Extended Kalman filter (thesis eqs. 5.27-5.34) with the model's exact Jacobians.

Prediction (5.27-5.29, additive process noise, ``L = I``)::

    x_p = f(x_m, u),   P_p = A P_m A^T + Q,   A = df/dx at (x_m, u)

(the thesis prints ``A^T P A``; the covariance of ``A x`` is ``A P A^T``). Correction (5.30-5.34,
additive measurement noise, ``M = I``) with the Joseph form of 5.33, which keeps ``P``
symmetric positive definite for any gain::

    H = dh/dx at x_p,   S = H P_p H^T + R,   K = P_p H^T S^-1,
    x_m = x_p + K (z - h(x_p)),   P_m = (I - K H) P_p (I - K H)^T + K R K^T

``A`` comes from ``model.step_and_jacobians`` (one call, e.g. the point-mass model's exact
derivative of its integrator) or ``model.step`` and ``model.jacobians``; ``H`` from the
measurement model's casadi Jacobian.
"""

from __future__ import annotations

import numpy as np

from .base import KalmanEstimator


class ExtendedKalmanFilter(KalmanEstimator):
    """EKF on a :class:`~tensegrity_gym.dynamics.base.DynamicsModel` (arguments: :class:`~.base.KalmanEstimator`)."""

    name = "ekf"

    def _filter_step(
        self, x: np.ndarray, p: np.ndarray, z: np.ndarray, u: np.ndarray, step: int
    ) -> tuple[np.ndarray, np.ndarray]:
        model = self.model
        if hasattr(model, "step_and_jacobians"):
            x_p, a, _ = model.step_and_jacobians(x, u)
        else:
            x_p, (a, _) = model.step(x, u), model.jacobians(x, u)
        p_p = a @ p @ a.T + self.Q
        if z is None:
            return x_p, p_p
        z_hat, h = self.measurement.jacobian(x_p)
        ph_t = p_p @ h.T
        s = h @ ph_t + self.R
        innovation = z - z_hat
        if not self._accept(innovation, s, step):
            return x_p, p_p
        k = self._solve_gain(ph_t, s, step)
        x_m = x_p + k @ innovation
        i_kh = np.eye(self.nx) - k @ h
        p_m = i_kh @ p_p @ i_kh.T + k @ self.R @ k.T
        return x_m, p_m


__all__ = ["ExtendedKalmanFilter"]
