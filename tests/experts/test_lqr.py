"""Finite-horizon LQR and the LQR trajectory tracker (thesis sec. 4.8) on linear systems."""

from __future__ import annotations

import numpy as np
import pytest

from experts.lqr import LQRTracker, lqr_gains, weight_matrix


class LinearModel:
    """x' = A x + B u on R^n, with an optional constant drift c (a model/reference mismatch)."""

    def __init__(self, A: np.ndarray, B: np.ndarray, c: np.ndarray | None = None, dt: float = 0.1) -> None:
        self.A, self.B, self.dt = A, B, dt
        self.c = np.zeros(A.shape[0]) if c is None else c
        self.nx = self.ndx = A.shape[0]
        self.nu = B.shape[1]

    def step(self, x, u):
        return self.A @ x + self.B @ u + self.c

    def jacobians(self, x, u):
        return self.A, self.B

    def diff(self, x, x_ref):
        return x - x_ref


def planar_double_integrator(dt: float = 0.1, c=None) -> LinearModel:
    A = np.kron(np.eye(2), np.array([[1.0, dt], [0.0, 1.0]]))
    B = np.kron(np.eye(2), np.array([[0.5 * dt * dt], [dt]]))
    return LinearModel(A, B, c, dt)


def reference(model: LinearModel, T: int = 60):
    t = np.arange(T) * model.dt
    U = 0.5 * np.column_stack([np.sin(2 * t), np.cos(1.5 * t)])
    X = [np.array([0.0, 0.2, 0.0, -0.1])]
    for u in U:
        X.append(model.step(X[-1], u))
    return np.array(X), U


def closed_loop(model, tracker, x0):
    X, U = [x0], []
    for t in range(tracker.horizon):
        U.append(tracker.control(X[-1], t))
        X.append(model.step(X[-1], U[-1]))
    return np.array(X), np.array(U)


def test_lqr_gains_are_the_batch_optimum():
    rng = np.random.default_rng(0)
    n, m, T = 3, 2, 15
    A = np.stack([np.eye(n) + 0.2 * rng.standard_normal((n, n)) for _ in range(T)])  # time-varying
    B = np.stack([rng.standard_normal((n, m)) for _ in range(T)])
    Q, R, Qf = np.eye(n), 0.5 * np.eye(m), 3.0 * np.eye(n)
    K, P = lqr_gains(A, B, Q, R, Qf)
    x0 = rng.standard_normal(n)
    x, J, U = x0, 0.0, []
    for t in range(T):
        u = K[t] @ x
        J += x @ Q @ x + u @ R @ u
        U.append(u)
        x = A[t] @ x + B[t] @ u
    J += x @ Qf @ x
    assert J == pytest.approx(x0 @ P[0] @ x0, rel=1e-10)  # V_0(x0) = x0' P_0 x0
    # the stacked least-squares solution over all inputs
    Su = np.zeros(((T + 1) * n, T * m))
    Sx = np.zeros(((T + 1) * n, n))
    Sx[:n] = np.eye(n)
    for t in range(T):
        Sx[(t + 1) * n : (t + 2) * n] = A[t] @ Sx[t * n : (t + 1) * n]
        Su[(t + 1) * n : (t + 2) * n] = A[t] @ Su[t * n : (t + 1) * n]
        Su[(t + 1) * n : (t + 2) * n, t * m : (t + 1) * m] = B[t]
    Qbar = np.kron(np.eye(T + 1), Q)
    Qbar[-n:, -n:] = Qf
    U_star = -np.linalg.solve(Su.T @ Qbar @ Su + np.kron(np.eye(T), R), Su.T @ Qbar @ Sx @ x0)
    np.testing.assert_allclose(np.ravel(U), U_star, atol=1e-10)


def test_weight_matrix_forms():
    np.testing.assert_array_equal(weight_matrix(2.0, 3), 2.0 * np.eye(3))
    np.testing.assert_array_equal(weight_matrix([1.0, 2.0], 2), np.diag([1.0, 2.0]))
    with pytest.raises(ValueError):
        weight_matrix(np.ones((2, 3)), 2)


def test_tracker_follows_reference_exactly_and_rejects_a_perturbation():
    model = planar_double_integrator()
    X_ref, U_ref = reference(model)
    tracker = LQRTracker(model, X_ref, U_ref, Q=np.diag([10.0, 1.0, 10.0, 1.0]), R=0.1, Qf=100.0)
    X, U = closed_loop(model, tracker, X_ref[0])
    np.testing.assert_allclose(U, U_ref, atol=1e-12)
    np.testing.assert_allclose(X, X_ref, atol=1e-12)

    X, U = closed_loop(model, tracker, X_ref[0] + np.array([0.3, -0.2, -0.25, 0.1]))
    err = np.linalg.norm(X - X_ref, axis=1)
    assert err[-1] < 0.02 * err[0]
    assert np.all(err[20:] < 0.3 * err[0])
    assert np.all(np.abs(U) <= 1.0)
    with pytest.raises(IndexError):
        tracker.control(X_ref[0], tracker.horizon)


def test_tracker_respects_the_box():
    model = planar_double_integrator()
    X_ref, U_ref = reference(model)
    tracker = LQRTracker(model, X_ref, U_ref, Q=100.0, R=0.01, u_min=-0.6, u_max=0.6)
    X, U = closed_loop(model, tracker, X_ref[0] + np.array([1.0, 0.0, -1.0, 0.0]))
    assert np.all(np.abs(U) <= 0.6) and np.any(np.abs(U) == 0.6)
    err = np.linalg.norm(X - X_ref, axis=1)
    assert err[-1] < 0.05 * err[0]


def test_feedforward_compensates_a_reference_defect():
    """A reference from a nominal model tracked on a plant with a constant drift (eq. 4.34's z_k):
    the feed-forward tracker is the optimal affine LQR, so its cost is lower, its error smaller."""
    nominal = planar_double_integrator()
    X_ref, U_ref = reference(nominal)
    plant = planar_double_integrator(c=np.array([0.0, 0.01, 0.0, -0.01]))
    Q, R = np.diag([10.0, 1.0, 10.0, 1.0]), 0.1
    costs, final_err = [], []
    for ff in (False, True):
        tracker = LQRTracker(plant, X_ref, U_ref, Q=Q, R=R, Qf=Q, feedforward=ff, u_min=-np.inf, u_max=np.inf)
        X, U = closed_loop(plant, tracker, X_ref[0])
        dX, dU = X - X_ref, U - U_ref
        costs.append(np.einsum("ti,ij,tj->", dX, Q, dX) + R * np.sum(dU**2))
        final_err.append(np.linalg.norm(dX[-1]))
    assert costs[1] < 0.5 * costs[0]
    assert final_err[1] < final_err[0]
