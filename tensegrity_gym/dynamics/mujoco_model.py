"""MuJoCo itself as a dynamics model: the perfect-model upper bound for the experts.

The state is MuJoCo's own ``[qpos, qvel, act]`` (42 + 36 + 24 = 102 for the 24-motor six-bar);
derivatives live in MuJoCo's tangent space ``[dq (nv), qvel (nv), act (na)]`` (96), so ``A`` is
96 × 96 and ``B`` is 96 × nu, exactly the thesis's 96-dimensional state. One control step is
``frame_skip`` physics steps with the control held; its Jacobians chain ``mjd_transitionFD``
of every physics step.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np

from .limits import input_bounds


class MujocoModel:
    """Discrete-time model over one env control step: the env's own ``MjModel`` (shared, so it sees
    domain randomisation and faults exactly as the env does: no model mismatch) and a private ``MjData``."""

    def __init__(self, env: gym.Env, fd_eps: float = 1e-6, centered: bool = False) -> None:
        u = env.unwrapped
        self.model = u.model
        self.data = mujoco.MjData(self.model)
        self.topology = u.topology
        self.frame_skip = int(u.frame_skip)
        self.dt = float(u.dt)
        m = self.model
        self.nq, self.nv, self.na = m.nq, m.nv, m.na
        self.nx = m.nq + m.nv + m.na
        self.ndx = 2 * m.nv + m.na
        self.nu = self.nw = self.topology.n_motors  # nw: a disturbance on every motor (DynamicsModel)
        # The env's integrator actuators (actuated cables, then rod-length servos): act order.
        actuated = u._actuated
        self.actuated = actuated
        # ctrl = ctrl_map @ u: motor inputs (fractions of max speed) -> actuator controls (m/s).
        self.ctrl_map = np.zeros((m.nu, self.nu))
        self.ctrl_map[actuated] = u._ctrl_map
        self.rest_lo, self.rest_hi = m.actuator_actrange[actuated].T
        self.fd_eps, self.centered = fd_eps, centered

    # --- state ------------------------------------------------------------------------------
    def state_from_env(self, env: gym.Env) -> np.ndarray:
        d = env.unwrapped.data
        return np.concatenate([d.qpos, d.qvel, d.act])

    def _load(self, x: np.ndarray) -> None:
        d = self.data
        d.qpos[:] = x[: self.nq]
        d.qvel[:] = x[self.nq : self.nq + self.nv]
        d.act[:] = x[self.nq + self.nv :]

    def _state(self) -> np.ndarray:
        d = self.data
        return np.concatenate([d.qpos, d.qvel, d.act])

    def diff(self, x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
        dq = np.zeros(self.nv)
        mujoco.mj_differentiatePos(self.model, dq, 1.0, x_ref[: self.nq], x[: self.nq])
        return np.concatenate([dq, x[self.nq :] - x_ref[self.nq :]])

    # --- dynamics ---------------------------------------------------------------------------
    def step(self, x: np.ndarray, u: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        """Next state; ``w`` (nu,) is added to the clipped input, as the env's actuator disturbance
        (MuJoCo's ctrlrange then limits every cable to max cable speed)."""
        self._load(x)
        self.data.ctrl[:] = self.ctrl_map @ self._motor(u, w)
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        return self._state()

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Chain of per-physics-step finite-difference Jacobians over one control step."""
        A, Bc = self._chain(x, self.ctrl_map @ np.clip(u, -1.0, 1.0))
        return A, Bc @ self.ctrl_map

    def jacobians_uw(
        self, x: np.ndarray, u: np.ndarray, w: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``A``, ``B`` and ``Bw = d step / dw`` (ndx, nu): ``Bw`` is the derivative in the motor input
        ``clip(u) + w``, ``B`` the same with the columns of saturated inputs (``|u| > 1``) zeroed."""
        A, Bc = self._chain(x, self.ctrl_map @ self._motor(u, w))
        Bw = Bc @ self.ctrl_map
        return A, Bw * (np.abs(np.asarray(u, dtype=float)) <= 1.0), Bw

    @staticmethod
    def _motor(u: np.ndarray, w: np.ndarray | None) -> np.ndarray:
        m = np.clip(np.asarray(u, dtype=float), -1.0, 1.0)
        return m if w is None else m + np.asarray(w, dtype=float)

    def _chain(self, x: np.ndarray, ctrl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A`` (ndx, ndx) and ``d step / d ctrl`` (ndx, model.nu) over one control step."""
        self._load(x)
        self.data.ctrl[:] = ctrl
        n, nc = self.ndx, self.model.nu
        A = np.eye(n)
        Bc = np.zeros((n, nc))
        a = np.zeros((n, n))
        b = np.zeros((n, nc))
        for _ in range(self.frame_skip):
            mujoco.mjd_transitionFD(self.model, self.data, self.fd_eps, self.centered, a, b, None, None)
            A = a @ A
            Bc = a @ Bc + b
            mujoco.mj_step(self.model, self.data)
        return A, Bc

    def input_bounds(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Motor bounds in [-1, 1] that keep rest lengths sitting on a bound from moving past it."""
        rest = x[self.nq + self.nv :]
        return input_bounds(rest, self.rest_lo, self.rest_hi, self.ctrl_map[self.actuated])

    # --- features ---------------------------------------------------------------------------
    def _com_jacobian(self, x: np.ndarray) -> np.ndarray:
        self._load(x)
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        jac = np.zeros((3, self.nv))
        mujoco.mj_jacSubtreeCom(self.model, self.data, jac, 0)
        return jac

    def com_position(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        jac = self._com_jacobian(x)
        J = np.zeros((3, self.ndx))
        J[:, : self.nv] = jac
        return self.data.subtree_com[0].copy(), J

    def com_velocity(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """CoM velocity and its Jacobian w.r.t. qvel (the d/dq term, second order, is dropped)."""
        jac = self._com_jacobian(x)
        J = np.zeros((3, self.ndx))
        J[:, self.nv : 2 * self.nv] = jac
        return jac @ x[self.nq : self.nq + self.nv], J

    def rest_lengths(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        J = np.zeros((self.na, self.ndx))
        J[:, 2 * self.nv :] = np.eye(self.na)
        return x[self.nq + self.nv :].copy(), J
