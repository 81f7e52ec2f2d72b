"""The interface every dynamics model offers to the experts (iLQR, MPC, LQR tracking).

A model is a discrete-time system ``x' = step(x, u)`` over one control step ``dt`` (s) with
motor inputs ``u`` in [-1, 1]^nu (fractions of max cable speed, exactly the env's action).
States may live on a manifold (MuJoCo's free-joint quaternions); all derivatives are taken in
the tangent space of dimension ``ndx``, and ``diff`` / ``integrate`` move between the two.
Features the costs need (centre-of-mass velocity, rest lengths) come with their Jacobians, so
the solver never needs to know what a tensegrity is.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class DynamicsModel(Protocol):
    nx: int  # state size
    ndx: int  # tangent size (== nx for vector states)
    nu: int  # motor inputs
    dt: float  # control step (s)

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Next state (nx,) from state (nx,) and input (nu,)."""

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A = d step / dx`` (ndx, ndx) and ``B = d step / du`` (ndx, nu) in the tangent space."""

    def diff(self, x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
        """Tangent vector (ndx,) taking ``x_ref`` to ``x``."""

    def com_velocity(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre-of-mass velocity (3,) m/s and its Jacobian (3, ndx)."""

    def com_position(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre-of-mass position (3,) m and its Jacobian (3, ndx)."""

    def rest_lengths(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rest lengths of the actuated cables (A,) m and their Jacobian (A, ndx)."""

    def state_from_env(self, env) -> np.ndarray:
        """This model's state (nx,) for the current state of a ``Tensegrity/*`` env."""
