"""Small models for the filter tests (not tests themselves): a linear Gaussian system and a pendulum."""

from __future__ import annotations

import numpy as np


class LinearModel:
    """``x' = A x + B u`` (a DynamicsModel-like object whose step takes stacks)."""

    accepts_stacks = True

    def __init__(self, a: np.ndarray, b: np.ndarray, dt: float = 0.01) -> None:
        self.a, self.b, self.dt = a, b, dt
        self.nx = self.ndx = a.shape[0]
        self.nu = b.shape[1]

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return x @ self.a.T + u @ self.b.T

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.a, self.b


class LinearMeasurement:
    """``z = C x``."""

    def __init__(self, c: np.ndarray) -> None:
        self.c = c
        self.nz, self.nx = c.shape

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.c @ x

    def jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.c @ x, self.c

    def batch(self, xs: np.ndarray) -> np.ndarray:
        return xs @ self.c.T


class Pendulum:
    """Damped pendulum ``[angle, rate]``, semi-implicit Euler, torque input; stacks allowed."""

    accepts_stacks = True
    nx = ndx = 2
    nu = 1
    dt = 0.01

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        th, w = x[..., 0], x[..., 1]
        w1 = w + self.dt * (-9.81 * np.sin(th) - 0.1 * w + np.asarray(u)[..., 0])
        return np.stack([th + self.dt * w1, w1], axis=-1)

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th, dt = x[0], self.dt
        dw = np.array([-9.81 * np.cos(th) * dt, 1 - 0.1 * dt])
        a = np.array([[1.0, 0.0], [0.0, 0.0]])
        a[1] = dw
        a[0] = np.array([1.0, 0.0]) + dt * dw
        return a, np.array([[dt * dt], [dt]])


class PendulumSensor:
    """Tip position ``[sin(angle), -cos(angle)]`` and the rate."""

    nz, nx = 3, 2

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.batch(np.asarray(x)[None])[0]

    def jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = x[0]
        return self(x), np.array([[np.cos(th), 0.0], [np.sin(th), 0.0], [0.0, 1.0]])

    def batch(self, xs: np.ndarray) -> np.ndarray:
        return np.stack([np.sin(xs[:, 0]), -np.cos(xs[:, 0]), xs[:, 1]], axis=1)
