"""Measurement model ``z = h(x)`` of the onboard sensors (thesis eqs. 5.17-5.21), in casadi.

On the point-mass state ``x = [p (3P), v (3P), l0 (A)]`` of
:class:`~tensegrity_gym.dynamics.point_mass.PointMassModel` (nodes first, then the payload),
``h`` returns exactly the env's noiseless ``obs_mode="sensors"`` observation without the command:

* rod unit vectors (3R): ``u_i = p_b - p_a`` for rod ``i = (a, b)`` of ``topology.rods``,
  ``z_i = u_i / |u_i|`` (5.17-5.19: ``u_i = -(R_i (x) I_3) p``; the env's rod body z axes run
  along the chord from the first to the second node, bent rods included),
* rest-length deviations (A): ``l0 - neutral`` m (5.20 with ``eta_i = 1``: the encoders read
  rest length; the env reports it relative to the neutral rest length),
* node velocities (3N, with ``velocities=True``): ``v`` of the nodes, world frame, m/s (5.21),
  the payload's velocity not included.

``h`` and its exact Jacobian ``H = dh/dx`` (nz, nx) are casadi Functions (SX, evaluated by
casadi's virtual machine through preallocated buffers); :meth:`MeasurementModel.batch`
evaluates ``h`` at a stack of states (T, nx) in one mapped call (the UKF's sigma points).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ..topology import Topology


class _Evaluator:
    """A casadi Function called on numpy arrays through reused buffers, one per batch size."""

    def __init__(self, function: ca.Function, nx: int) -> None:
        self.function, self.nx = function, nx
        self._cache: dict[int, tuple[Any, Any, np.ndarray, list[np.ndarray]]] = {}

    def __call__(self, xs: np.ndarray) -> list[np.ndarray]:
        """Outputs at the states ``xs`` (T, nx), each (T, nnz) row-major copies."""
        n = len(xs)
        if n not in self._cache:
            f = self.function if n == 1 else self.function.map(n)
            buf, run = f.buffer()
            arg = np.zeros(n * self.nx)
            buf.set_arg(0, memoryview(arg))
            outs = []
            for i in range(f.n_out()):
                out = np.zeros(f.nnz_out(i))
                buf.set_res(i, memoryview(out))
                outs.append(out)
            self._cache[n] = (buf, run, arg, outs)
        _, run, arg, outs = self._cache[n]
        arg[:] = np.ascontiguousarray(xs, dtype=float).reshape(-1)  # column-major (nx, T) == row-major (T, nx)
        run()
        return [o.reshape(n, -1).copy() for o in outs]


class MeasurementModel:
    """``h(x)`` of the sensors of one robot variant (module docstring) with its exact Jacobian.

    Args:
        topology: the robot (rods, actuated cables, payload or not).
        n_points: point masses in the state (nodes, plus one for a payload).
        neutral_rest: (A,) neutral rest lengths (m) of the actuated cables, the encoders' zero
            (the env's ``rest.rest_lengths[topology.actuated_cables]``).
        velocities: include the node velocities (env kwarg ``sensor_velocities=True``).

    Attributes:
        nx, nz: state and measurement sizes; ``layout``: slices ``rod_vectors``,
        ``rest_deviation`` and (with velocities) ``node_velocities`` of z, as the env's
        ``obs_layout("sensors")`` without the command.
    """

    def __init__(self, topology: Topology, n_points: int, neutral_rest: np.ndarray, velocities: bool = True) -> None:
        self.topology = topology
        self.n_points = int(n_points)
        self.neutral_rest = np.asarray(neutral_rest, dtype=float).copy()
        n_act = len(topology.actuated_cables)
        if self.neutral_rest.shape != (n_act,):
            shape = self.neutral_rest.shape
            raise ValueError(f"neutral_rest must have shape ({n_act},) (actuated cables), got {shape}")
        if self.n_points < topology.n_nodes:
            raise ValueError(f"n_points must be >= {topology.n_nodes} (the nodes), got {n_points}")
        self.velocities = bool(velocities)
        self.nx = 6 * self.n_points + n_act
        sizes = [("rod_vectors", 3 * topology.n_rods), ("rest_deviation", n_act)]
        if self.velocities:
            sizes.append(("node_velocities", 3 * topology.n_nodes))
        self.layout: dict[str, slice] = {}
        start = 0
        for name, size in sizes:
            self.layout[name] = slice(start, start + size)
            start += size
        self.nz = start
        x = ca.SX.sym("x", self.nx)
        z = self._symbolic(x)
        self.function = ca.Function("h", [x], [z])
        self.jacobian_function = ca.Function("h_jac", [x], [z, ca.densify(ca.jacobian(z, x)).T])
        self._h = _Evaluator(self.function, self.nx)
        self._jac = _Evaluator(self.jacobian_function, self.nx)

    @classmethod
    def from_env(cls, env, n_points: int | None = None) -> MeasurementModel:
        """The sensors of a ``Tensegrity/*`` env (its topology, neutral rest lengths, velocity option)."""
        u = env.unwrapped
        topo = u.topology
        if n_points is None:
            n_points = topo.n_nodes + int(topo.has_payload)
        neutral = u.rest.rest_lengths[topo.actuated_cables]
        return cls(topo, n_points, neutral, velocities="node_velocities" in u.obs_layout("sensors"))

    def _symbolic(self, x: ca.SX) -> ca.SX:
        m = 3 * self.n_points
        p = ca.reshape(x[:m], 3, self.n_points)
        parts = []
        for a, b in self.topology.rods:  # 5.17: u_i = p_b - p_a, z_i = u_i / |u_i|
            d = p[:, int(b)] - p[:, int(a)]
            parts.append(d / ca.norm_2(d))
        parts.append(x[2 * m :] - ca.DM(self.neutral_rest))  # 5.20
        if self.velocities:  # 5.21: node velocities, nodes only
            parts.append(x[m : m + 3 * self.topology.n_nodes])
        return ca.vertcat(*parts)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """``h(x)`` (nz,) of one state (nx,)."""
        return self._h(self._check(x)[None])[0][0]

    def batch(self, xs: np.ndarray) -> np.ndarray:
        """``h`` (T, nz) of a stack of states (T, nx), one mapped casadi call."""
        xs = np.asarray(xs, dtype=float)
        if xs.ndim != 2 or xs.shape[1] != self.nx:
            raise ValueError(f"xs must have shape (T, {self.nx}), got {xs.shape}")
        return self._h(xs)[0]

    def jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``h(x)`` (nz,) and the exact ``H = dh/dx`` (nz, nx) (thesis 5.34)."""
        z, jac_t = self._jac(self._check(x)[None])
        return z[0], jac_t[0].reshape(self.nz, self.nx)  # column-major (nx, nz) == row-major (nz, nx)

    def _check(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.nx,):
            raise ValueError(f"x must have shape ({self.nx},), got {x.shape}")
        return x


__all__ = ["MeasurementModel"]
