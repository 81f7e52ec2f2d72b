"""Finite-horizon, time-varying discrete LQR and LQR trajectory tracking (thesis sec. 4.8).

``lqr_gains`` is the backward Riccati recursion for ``x_{k+1} = A_k x_k + B_k u_k`` and the cost
``sum_k x_k' Q x_k + u_k' R u_k + x_N' Qf x_N`` (thesis eq. 4.32, cross terms neglected as the
thesis does); ``LQRTracker`` linearises a nonlinear model along a reference trajectory and tracks
it with those gains (eqs. 4.26-4.34). Both are generic: states may live on a manifold, all gains
act on the tangent difference ``model.diff(x, x_ref)``.

Gains follow the convention ``u = K x`` (``K = -(R + B'PB)^-1 B'PA``), the same as the iLQR
feedback in :mod:`experts.ilqr`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

ArrayLike = Any  # float, (n,) diagonal or (n, n) matrix


def weight_matrix(w: ArrayLike, n: int) -> np.ndarray:
    """A weight given as a scalar, a diagonal (n,) or a matrix (n, n), as an (n, n) array."""
    w = np.asarray(w, dtype=float)
    if w.ndim == 0:
        return float(w) * np.eye(n)
    if w.shape == (n,):
        return np.diag(w)
    if w.shape == (n, n):
        return w
    raise ValueError(f"weight must be a scalar, shape ({n},) or ({n}, {n}); got shape {w.shape}")


def input_box(model: Any, x: np.ndarray, u_min: np.ndarray, u_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Input bounds (lo (nu,), hi (nu,)) at state ``x``: the fixed box, intersected with the model's
    state-dependent ``input_bounds(x)`` when the model offers one (e.g. a cable rest length at its
    limit may only be driven back)."""
    bounds = getattr(model, "input_bounds", None)
    if bounds is None:
        return u_min, u_max
    lo, hi = bounds(x)
    return np.maximum(u_min, lo), np.minimum(u_max, hi)


def _per_step(w: np.ndarray, T: int, n: int, name: str) -> np.ndarray:
    w = np.asarray(w, dtype=float)
    if w.shape == (n, n):
        return np.broadcast_to(w, (T, n, n))
    if w.shape == (T, n, n):
        return w
    raise ValueError(f"{name} must have shape ({n}, {n}) or ({T}, {n}, {n}); got {w.shape}")


def lqr_gains(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, Qf: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Backward Riccati recursion of the finite-horizon time-varying LQR.

    Args:
        A: (T, n, n) state Jacobians; B: (T, n, m) input Jacobians.
        Q: (n, n) or (T, n, n) stage state weight (PSD); R: (m, m) or (T, m, m) input weight (PD).
        Qf: (n, n) terminal weight.

    Returns:
        K (T, m, n), the optimal feedback ``u_k = K_k x_k``, and P (T+1, n, n), the cost-to-go
        matrices (``V_k(x) = x' P_k x``).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    T, n, m = B.shape
    Q = _per_step(Q, T, n, "Q")
    R = _per_step(R, T, m, "R")
    K = np.empty((T, m, n))
    P = np.empty((T + 1, n, n))
    P[T] = Qf
    for t in range(T - 1, -1, -1):
        PA = P[t + 1] @ A[t]
        PB = P[t + 1] @ B[t]
        K[t] = -np.linalg.solve(R[t] + B[t].T @ PB, B[t].T @ PA)
        Pt = Q[t] + A[t].T @ PA + PA.T @ B[t] @ K[t]
        P[t] = 0.5 * (Pt + Pt.T)
    return K, P


class LQRTracker:
    """Time-varying LQR tracking of a reference trajectory of a nonlinear model (thesis sec. 4.8).

    The model is linearised along the reference, ``A_k, B_k = model.jacobians(X_ref[k], U_ref[k])``
    (eqs. 4.26-4.28), and the tracking cost ``sum dx' Q dx + du' R du + dx_N' Qf dx_N`` on the tangent
    error ``dx = diff(x, X_ref[k])`` and ``du = u - U_ref[k]`` (eq. 4.32) is minimised by the Riccati
    gains. With ``feedforward=True`` the reference's dynamic defect
    ``z_k = diff(step(X_ref[k], U_ref[k]), X_ref[k+1])`` enters as the augmented constant state of
    eq. 4.34, which adds a feed-forward term ``k_k`` (zero for a dynamically consistent reference)::

        u_k = clip(U_ref[k] + k_k + K_k diff(x, X_ref[k]), lo(x), hi(x))

    Args:
        model: a :class:`~tensegrity_gym.dynamics.base.DynamicsModel`.
        X_ref: (T+1, nx) reference states; U_ref: (T, nu) reference inputs.
        Q, R, Qf: weights on the tangent error (ndx) and input (nu); scalar, diagonal or matrix.
            ``Qf`` defaults to ``Q``.
        u_min, u_max: input box (scalar or (nu,)); intersected with ``model.input_bounds(x)``.
        feedforward: account for the reference's defect (eq. 4.34).
    """

    def __init__(
        self,
        model: Any,
        X_ref: np.ndarray,
        U_ref: np.ndarray,
        Q: ArrayLike,
        R: ArrayLike,
        Qf: ArrayLike | None = None,
        u_min: ArrayLike = -1.0,
        u_max: ArrayLike = 1.0,
        feedforward: bool = True,
    ) -> None:
        self.model = model
        self.X_ref = np.asarray(X_ref, dtype=float)
        self.U_ref = np.asarray(U_ref, dtype=float)
        T, nu = self.U_ref.shape
        if self.X_ref.shape[0] != T + 1:
            raise ValueError(f"X_ref must have T+1 = {T + 1} rows for {T} inputs; got {self.X_ref.shape[0]}")
        n = model.ndx
        self.u_min = np.broadcast_to(np.asarray(u_min, dtype=float), (nu,))
        self.u_max = np.broadcast_to(np.asarray(u_max, dtype=float), (nu,))
        Qm, Rm = weight_matrix(Q, n), weight_matrix(R, nu)
        Qfm = Qm if Qf is None else weight_matrix(Qf, n)
        A = np.empty((T, n, n))
        B = np.empty((T, n, nu))
        for t in range(T):
            A[t], B[t] = model.jacobians(self.X_ref[t], self.U_ref[t])
        if feedforward:
            # Augmented error state [dx; 1] of eq. 4.34: dx_{k+1} = A dx + B du + z_k.
            Aa = np.zeros((T, n + 1, n + 1))
            Aa[:, :n, :n] = A
            Aa[:, n, n] = 1.0
            for t in range(T):
                Aa[t, :n, n] = model.diff(model.step(self.X_ref[t], self.U_ref[t]), self.X_ref[t + 1])
            Ba = np.concatenate([B, np.zeros((T, 1, nu))], axis=1)
            pad = np.zeros((n + 1, n + 1))
            Qa, Qfa = pad.copy(), pad.copy()
            Qa[:n, :n], Qfa[:n, :n] = Qm, Qfm
            Ka, self.P = lqr_gains(Aa, Ba, Qa, Rm, Qfa)
            self.K, self.k_ff = Ka[:, :, :n], Ka[:, :, n]
        else:
            self.K, self.P = lqr_gains(A, B, Qm, Rm, Qfm)
            self.k_ff = np.zeros((T, nu))
        self.A, self.B = A, B

    @property
    def horizon(self) -> int:
        """Number of reference inputs T."""
        return self.U_ref.shape[0]

    def control(self, x: np.ndarray, k: int) -> np.ndarray:
        """Input (nu,) at step ``k`` (0 <= k < T) for the measured state ``x`` (nx,)."""
        if not 0 <= k < self.horizon:
            raise IndexError(f"step {k} is outside the reference (0 <= k < {self.horizon})")
        u = self.U_ref[k] + self.k_ff[k] + self.K[k] @ self.model.diff(x, self.X_ref[k])
        lo, hi = input_box(self.model, x, self.u_min, self.u_max)
        return np.clip(u, lo, hi)

    __call__ = control
