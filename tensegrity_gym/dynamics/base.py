"""The interface every dynamics model offers to the experts (iLQR, MPC, LQR tracking).

A model is a discrete-time system ``x' = step(x, u)`` over one control step ``dt`` (s) with
motor inputs ``u`` in [-1, 1]^nu (fractions of max cable speed, exactly the env's action).
States may live on a manifold (MuJoCo's free-joint quaternions); all derivatives are taken in
the tangent space of dimension ``ndx``, and ``diff`` / ``integrate`` move between the two.
Features the costs need (centre-of-mass velocity, rest lengths) come with their Jacobians, so
the solver never needs to know what a tensegrity is.

**Disturbance input** (thesis sec. 6.4, ``f(x, u, w)``): ``w`` (nw,), default none (zero), acts on
the motors like ``u``: the motors run at ``clip(u, -1, 1) + w`` fractions of max cable speed, and
each cable still moves at most at max cable speed (``u_eff = clip(clip(u) + w, -1, 1)``; the env's
``set_actuator_disturbance`` does the same). ``jacobians_uw`` adds ``Bw = d step / dw``: where
``|u_i| > 1`` the clip of ``u`` zeroes column i of ``B`` only; where ``|u_eff_i| > 1`` the cable-speed
limit zeroes column i of both. Solvers that need ``w`` (the minimax iDG of
:mod:`experts.minimax`) ask for ``nw``, ``step(x, u, w)`` and ``jacobians_uw``; the rest call
``step(x, u)`` and ``jacobians(x, u)`` as before.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class DynamicsModel(Protocol):
    nx: int  # state size
    ndx: int  # tangent size (== nx for vector states)
    nu: int  # motor inputs
    nw: int  # disturbance inputs (== nu: one per motor)
    dt: float  # control step (s)

    def step(self, x: np.ndarray, u: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        """Next state (nx,) from state (nx,), input (nu,) and disturbance (nw,) (None: zero)."""

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A = d step / dx`` (ndx, ndx) and ``B = d step / du`` (ndx, nu) in the tangent space."""

    def jacobians_uw(
        self, x: np.ndarray, u: np.ndarray, w: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``A`` (ndx, ndx), ``B`` (ndx, nu) and ``Bw = d step / dw`` (ndx, nw) at ``(x, u, w)``."""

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
