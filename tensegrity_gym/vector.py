"""Native batched env: N tensegrity simulations stepped in C threads, one numpy pass for the rest.

:class:`TensegrityVectorEnv` is a Gymnasium ``VectorEnv`` over N :class:`~tensegrity_gym.envs.TensegrityEnv`
instances. The single envs own the model, the reset draws (face, yaw, heading from each env's own
``np_random``), the task objects and the physics read-outs; the vector env steps their ``MjData`` in a
persistent thread pool (MuJoCo releases the GIL inside ``mj_step``) with the env's own substep sequence,
then computes rewards, observations, terminations and the info of the whole batch in numpy. With the
same seeds it returns exactly the single envs' trajectories (``tests/test_vector.py``).

    envs = gym.make_vec("Tensegrity/SixBar-v0", num_envs=8, vectorization_mode="vector_entry_point")
    obs, info = envs.reset(seed=0)            # env i seeded with 0 + i
    obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())

Keywords: ``num_envs``; ``max_episode_steps`` (truncation, as ``TimeLimit``; ``gym.make_vec`` passes the
registered 1000; ``None``: never); ``num_threads`` (default: the CPUs this process may use, at most
``num_envs``); ``autoreset_mode`` (``AutoresetMode.NEXT_STEP`` by default, as Gymnasium's own vector envs;
``SAME_STEP`` puts ``final_obs`` / ``final_info`` in the info; ``DISABLED`` expects
``reset(options={"reset_mask": ...})``); ``backend`` (``"c"``, this class, or ``"warp"``: MuJoCo Warp worlds on a
GPU, :mod:`tensegrity_gym.warp_backend`); every other keyword goes to ``TensegrityEnv`` unchanged.

Info: the single env's keys batched as Gymnasium's vector envs do (``info["com_height"]`` is an (N,)
float64 array, ``info["_com_height"]`` its mask, all True). Actions: an (N, n_motors) array of real
numbers; a wrong shape or dtype, or a non-finite value in any row, raises ``ValueError`` as in the single
env. Faults and actuator disturbances: ``call("set_faults", ...)`` / ``call("set_actuator_disturbance", ...)``
(or with ``indices=``) on the sub-envs; the vector env re-reads them after every ``call``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .envs.tensegrity import MAX_SPEED, TensegrityEnv
from .physics import cable_tensions
from .tasks import HeadingTask

REWARD_KEYS = ("reward_forward", "reward_shape", "reward_ctrl", "reward_survive", "reward_low_com")


def check_batch_arguments(num_envs: Any, max_episode_steps: Any) -> None:
    """ValueError unless ``num_envs`` is an integer >= 1 and ``max_episode_steps`` None or one (every backend)."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    if max_episode_steps is not None and (isinstance(max_episode_steps, bool) or
                                          not isinstance(max_episode_steps, int | np.integer) or
                                          max_episode_steps < 1):  # fmt: skip
        raise ValueError(f"max_episode_steps must be None or an integer >= 1, got {max_episode_steps!r}")


class TensegrityVectorEnv(VectorEnv):
    """N tensegrity envs stepped in C threads; see the module docstring for the keywords."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array", "depth_array", "rgbd_tuple"]}

    def __new__(cls, *args: Any, backend: str = "c", **kwargs: Any):
        """``backend="c"`` (default): this class; ``backend="warp"``: a
        :class:`~tensegrity_gym.warp_backend.WarpTensegrityVectorEnv` (MuJoCo Warp worlds, torch on device)."""
        if backend == "warp":
            from .warp_backend import WarpTensegrityVectorEnv

            return WarpTensegrityVectorEnv(*args, **kwargs)
        if backend != "c":
            raise ValueError(f'backend must be "c" or "warp", got {backend!r}')
        return super().__new__(cls)

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        num_threads: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        backend: str = "c",
        **env_kwargs: Any,
    ) -> None:
        check_batch_arguments(num_envs, max_episode_steps)
        if num_threads is None:
            num_threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
        elif isinstance(num_threads, bool) or not isinstance(num_threads, int | np.integer) or num_threads < 1:
            raise ValueError(f"num_threads must be None or an integer >= 1, got {num_threads!r}")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                             f"got {autoreset_mode!r}") from None  # fmt: skip
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")

        self.envs = [TensegrityEnv(render_mode=render_mode, **env_kwargs) for _ in range(int(num_envs))]
        e0 = self.envs[0]
        self.num_envs, self.render_mode = int(num_envs), render_mode
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode,
                         "render_fps": e0.metadata["render_fps"]}  # fmt: skip
        self.single_observation_space, self.single_action_space = e0.observation_space, e0.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.num_threads = min(int(num_threads), self.num_envs)
        self._pool = ThreadPoolExecutor(self.num_threads - 1, "tensegrity-step") if self.num_threads > 1 else None

        # Constants shared by all envs (same kwargs -> same model, rest state and reward weights).
        ph = e0.physics
        self._dt, self._obs_mode, self._sensor_velocities = e0._dt, e0._obs_mode, e0._sensor_velocities
        self._weights = (e0._forward_reward_weight, e0._forward_speed_cap, e0._shape_cost_weight,
                         e0._ctrl_cost_weight, e0._healthy_reward, e0._low_com_cost_weight)  # fmt: skip
        self._healthy_height, self._low_com, self._flat = e0._healthy_height, e0._low_com, e0._flat
        self._terminate_when_unhealthy = e0._terminate_when_unhealthy
        self._ctrl_map_t = e0._ctrl_map.T.copy()  # (n_motors, A): motor @ map_t = ctrl of the actuated cables
        self._neutral_rest = e0._neutral_rest
        self._node_sites, self._rod_bodies, self._payload = ph.node_sites, ph.rod_bodies, ph.payload
        n_vel = 3 * e0.topology.n_nodes
        self._vel_adr = slice(e0.model.sensor("v1").adr[0], e0.model.sensor("v1").adr[0] + n_vel)
        self._com_vel_adr = slice(e0.model.sensor("com_velocity").adr[0], e0.model.sensor("com_velocity").adr[0] + 3)
        # ctrl indices of the integrator actuators (act order), and the actuated cables among all cables
        self._ctrl_index, self._actuated, self._all_actuated = e0._actuated, ph.actuated, ph._all_actuated
        self._linear_dofs = e0._linear_dofs  # None: every joint is free (qvel in blocks of 6)
        # Plain heading tasks keep their command for the whole episode: no per-env task calls per step.
        self._fixed_command = isinstance(e0.task, HeadingTask) and e0.task.line_tolerance is None
        # Views into every MjData (MuJoCo updates them in place), stacked once per step.
        self._views = {
            "com": [e.data.subtree_com[0] for e in self.envs],
            "qvel": [e.data.qvel for e in self.envs],
            "act": [e.data.act for e in self.envs],
            "warnings": [e.data.warning.number for e in self.envs],
            "sites": [e.data.site_xpos for e in self.envs],
            "sensors": [e.data.sensordata for e in self.envs],
            "ten_length": [e.data.ten_length for e in self.envs],
            "ten_velocity": [e.data.ten_velocity for e in self.envs],
        }
        if self._obs_mode != "state":
            self._views["xmat"] = [e.data.xmat for e in self.envs]
        if self._payload is not None and self._obs_mode != "sensors":
            self._views["xpos"] = [e.data.xpos for e in self.envs]
        self._ctrl = [e.data.ctrl for e in self.envs]
        self._refresh_hooks()

        n = self.num_envs
        self._elapsed = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=bool)
        self._bad_count = np.zeros(n, dtype=np.int64)
        self._command = np.zeros((n, 2))
        self._com = np.zeros((n, 3))
        self._obs: Any = None
        self._info: dict[str, Any] = {}
        self._reset_done = False

    # --- Gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every env (or those of ``options["reset_mask"]``). ``seed``: an int (env i gets seed + i), a
        list of N ints / None, or None. Other ``options`` go to every env's reset (``face``, ``yaw``, ...)."""
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed must be an int, None or a list of {n} seeds, got {len(seeds)} seeds")
        options = dict(options) if options is not None else None
        mask = np.ones(n, dtype=bool)
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options.pop("reset_mask"))
            if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},) with a True value")
            options = options or None
        if not self._reset_done and not mask.all():
            raise ValueError("the first reset must reset every env (no reset_mask)")
        rows = np.flatnonzero(mask)
        results = [self.envs[i].reset(seed=seeds[i], options=options) for i in rows]
        if not self._reset_done:
            self._obs = self._empty_obs()
            self._info = {k: np.zeros((n, *np.shape(v)), dtype=_dtype(v)) for k, v in results[0][1].items()}
            self._reset_done = True
        else:  # fresh arrays: the info returned by the last step stays as it was
            self._obs, self._info = self._copy_obs(self._obs), {k: v.copy() for k, v in self._info.items()}
        self._write_resets(rows, results)
        self._autoreset[rows] = False
        return self._copy_obs(self._obs), _masked_info(self._info, mask)

    def step(self, actions: Any):
        if not self._reset_done:
            raise RuntimeError("call reset() before step()")
        a = self._check_actions(actions)
        n = self.num_envs
        mode = self.autoreset_mode
        resetting = self._autoreset.copy() if mode is AutoresetMode.NEXT_STEP else np.zeros(n, dtype=bool)
        if mode is AutoresetMode.DISABLED and self._autoreset.any():
            raise RuntimeError(f"autoreset_mode DISABLED: reset envs {np.flatnonzero(self._autoreset).tolist()} "
                               "with reset(options={'reset_mask': ...}) before stepping them")  # fmt: skip
        active = ~resetting
        rows = np.flatnonzero(active)

        # Controls: the same arithmetic as TensegrityEnv.step, over the batch.
        np.clip(a, -1.0, 1.0, out=a)
        motor = a + self._disturbance if self._disturbed else a
        if self._motor_faults:
            motor = motor * self._motor_scale
        ctrl = motor @ self._ctrl_map_t
        x0, y0 = self._com[:, 0].copy(), self._com[:, 1].copy()
        penetration = self._info["ground_penetration"].copy()
        self._run_physics(rows, ctrl, penetration)

        s = self._gather()
        com = s["com"]
        # Divergence: a new bad qpos/qvel/qacc warning, or a free-body linear velocity that is not <= MAX_SPEED.
        bad = s["warnings"].sum(axis=1)
        qvel = s["qvel"] if self._linear_dofs is None else s["qvel"][:, self._linear_dofs]
        speed_max = np.abs(qvel).reshape(n, -1, 6)[:, :, :3].max(axis=(1, 2))
        diverged = ((bad > self._bad_count) | ~(speed_max <= MAX_SPEED)) & active
        self._bad_count[active] = bad[active]

        w_fwd, cap, w_shape, w_ctrl, healthy_reward, w_low = self._weights
        command = self._command
        v = (command[:, 0] * (com[:, 0] - x0) + command[:, 1] * (com[:, 1] - y0)) / self._dt
        forward = w_fwd * np.minimum(v, cap)
        shape = w_shape * np.abs(s["act"] - self._neutral_rest).sum(axis=1) / self._neutral_rest.size
        ctrl_cost = w_ctrl * np.array([r @ r for r in a]) / a.shape[1]  # per row: the single env's dot product
        height = com[:, 2] if self._flat else com[:, 2] - np.array([self.envs[0].terrain.height_at(x, y)
                                                                      for x, y in com[:, :2]])  # fmt: skip
        lo, hi = self._healthy_height
        healthy = (lo <= height) & (height <= hi)
        survive = np.where(healthy, healthy_reward, 0.0)
        top, band = self._low_com
        low = w_low * np.minimum(np.maximum(top - height, 0.0) / band, 1.0)
        reward = forward + survive - shape - ctrl_cost - low

        ok = active & ~diverged
        done = np.zeros(n, dtype=bool)
        goal = self._info["goal_index"].copy()
        if not self._fixed_command:
            for i in np.flatnonzero(ok):
                task = self.envs[i].task
                task.update(com[i, :2])
                command[i] = task.command(com[i, :2])
                done[i], goal[i] = task.done, task.goal_index
        terminated = (~healthy if self._terminate_when_unhealthy else np.zeros(n, dtype=bool)) | done
        terminated = np.where(diverged, True, terminated & active)
        self._elapsed[active] += 1
        truncated = active & (self._elapsed >= self.max_episode_steps if self.max_episode_steps else False)
        reward = np.where(ok, reward, 0.0)

        obs = self._observe(s, command)
        tension_rest = self._rest_lengths(s["act"])
        info = {
            "com_position": com.copy(), "com_velocity": s["sensors"][:, self._com_vel_adr].copy(),
            "com_height": height, "command": command.copy(), "goal_index": goal,
            "cable_tensions": self._tensions(s, tension_rest), "rest_lengths": tension_rest,
            "ground_penetration": penetration,
            "is_healthy": healthy & ok, "diverged": diverged,
            "reward_forward": forward, "reward_shape": -shape, "reward_ctrl": -ctrl_cost,
            "reward_survive": survive, "reward_low_com": -low,
        }  # fmt: skip
        keep = ~ok  # diverged rows return the last finite observation and info; reset rows are rewritten below
        if keep.any():
            _copy_rows(obs, self._obs, keep)
            for k, value in info.items():
                if k not in ("is_healthy", "diverged"):
                    value[keep] = self._info[k][keep]
            for k in REWARD_KEYS:
                info[k][keep] = 0.0
        self._com = com
        self._obs, self._info = obs, info

        if resetting.any():  # next-step autoreset: the action of these envs was ignored
            reset_rows = np.flatnonzero(resetting)
            self._write_resets(reset_rows, [self.envs[i].reset() for i in reset_rows])
        out_info = self._batched_info(info)
        ended = terminated | truncated
        if mode is AutoresetMode.SAME_STEP and ended.any():
            ended_rows = np.flatnonzero(ended)
            final_obs = np.full(n, None, dtype=object)
            for i in ended_rows:
                final_obs[i] = _row(obs, i)
            final_info = _masked_info(info, ended)
            self._write_resets(ended_rows, [self.envs[i].reset() for i in ended_rows])
            out_info = self._batched_info(self._info)
            out_info.update(final_obs=final_obs, _final_obs=ended.copy(), final_info=final_info,
                            _final_info=ended.copy())  # fmt: skip
        self._autoreset = ended if mode is not AutoresetMode.SAME_STEP else np.zeros(n, dtype=bool)
        return self._copy_obs(self._obs), reward, terminated, truncated, out_info

    def render(self) -> tuple[Any, ...] | None:
        """Every env's frame (``render_mode`` as in the single env, without "human")."""
        if self.render_mode is None:
            return None
        return tuple(e.render() for e in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        for e in self.envs:
            e.close()

    # --- sub-env access (faults, disturbances, read-outs) ------------------------------------
    def call(self, name: str, *args: Any, indices: Sequence[int] | None = None, **kwargs: Any) -> tuple[Any, ...]:
        """Call method ``name`` (or read attribute ``name``) of the envs at ``indices`` (default all);
        afterwards the vector env re-reads the faults and disturbances of every env."""
        out = []
        for i in range(self.num_envs) if indices is None else indices:
            attr = getattr(self.envs[i], name)
            out.append(attr(*args, **kwargs) if callable(attr) else attr)
        self._refresh_hooks()
        return tuple(out)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """Attribute ``name`` of every env."""
        return tuple(getattr(e, name) for e in self.envs)

    # --- internals --------------------------------------------------------------------------
    def _refresh_hooks(self) -> None:
        envs = self.envs
        self._disturbance = np.stack([e._disturbance for e in envs])
        self._disturbed = any(e._disturbed for e in envs)
        self._motor_scale = np.stack([e._motor_scale for e in envs])
        self._motor_faults = any(e._motor_faults for e in envs)
        self._stiffness = np.stack([e.physics.stiffness for e in envs])
        self._damping = np.stack([e.physics.damping for e in envs])
        self._max_tension = np.stack([e.physics.max_tension for e in envs])
        self._passive_rest = np.stack([e.physics.passive_rest for e in envs])

    def _check_actions(self, actions: Any) -> np.ndarray:
        a = np.asarray(actions)
        if a.dtype.kind not in "fiu":
            raise ValueError(f"actions must be an array of real numbers, got dtype {a.dtype}")
        shape = (self.num_envs, *self.single_action_space.shape)
        if a.shape != shape:
            raise ValueError(f"actions must have shape {shape}, got {a.shape}")
        a = a.astype(np.float64)  # a copy: clipped in place
        finite = np.isfinite(a).all(axis=1)
        if not finite.all():
            raise ValueError(f"actions must be finite, got non-finite values in rows {np.flatnonzero(~finite).tolist()}"
                             )  # fmt: skip
        return a

    def _run_physics(self, rows: np.ndarray, ctrl: np.ndarray, penetration: np.ndarray) -> None:
        """Set the controls of the envs of ``rows``, run TensegrityEnv._do_substeps and read their ground
        penetration; chunks of envs in parallel threads (MuJoCo releases the GIL while it steps)."""
        envs, ctrls, actuated = self.envs, self._ctrl, self._ctrl_index

        def work(chunk: np.ndarray) -> None:
            for i in chunk:
                ctrls[i][actuated] = ctrl[i]
                envs[i]._do_substeps()
                penetration[i] = envs[i].physics.ground_penetration()

        if self._pool is None or len(rows) < 2:
            work(rows)
            return
        chunks = np.array_split(rows, min(self.num_threads, len(rows)))
        futures = [self._pool.submit(work, c) for c in chunks[1:]]
        work(chunks[0])
        for f in futures:
            f.result()

    def _gather(self) -> dict[str, np.ndarray]:
        s = {k: np.stack(v) for k, v in self._views.items()}
        w = self.envs[0]._bad_warnings
        s["warnings"] = s["warnings"][:, list(w)]
        return s

    def _observe(self, s: dict[str, np.ndarray], command: np.ndarray) -> Any:
        n, com = self.num_envs, s["com"]
        node_vel = s["sensors"][:, self._vel_adr]
        act = s["act"]

        def state() -> np.ndarray:
            parts = [(s["sites"][:, self._node_sites] - com[:, None, :]).reshape(n, -1), node_vel]
            if self._payload is not None:
                parts += [s["xpos"][:, self._payload] - com, s["qvel"][:, -6:-3]]
            return np.concatenate([*parts, act, command], axis=1)

        def sensors() -> np.ndarray:
            parts = [s["xmat"][:, self._rod_bodies][:, :, 2::3].reshape(n, -1), act - self._neutral_rest]
            if self._sensor_velocities:
                parts.append(node_vel)
            return np.concatenate([*parts, command], axis=1)

        if self._obs_mode == "state":
            return state()
        if self._obs_mode == "sensors":
            return sensors()
        return {"state": state(), "sensors": sensors()}

    def _rest_lengths(self, act: np.ndarray) -> np.ndarray:
        if self._all_actuated:
            return act.copy()
        rest = self._passive_rest.copy()
        rest[:, self._actuated] = act[:, : len(self._actuated)]  # rod lengths (if any) follow in act
        return rest

    def _tensions(self, s: dict[str, np.ndarray], rest: np.ndarray) -> np.ndarray:
        return cable_tensions(s["ten_length"], s["ten_velocity"], rest, self._stiffness, self._damping,
                              self._max_tension)  # fmt: skip

    def _empty_obs(self) -> Any:
        space = self.single_observation_space
        if isinstance(space, spaces.Dict):
            return {k: np.zeros((self.num_envs, *sp.shape)) for k, sp in space.items()}
        return np.zeros((self.num_envs, *space.shape))

    def _write_resets(self, rows: Sequence[int], results: Sequence[tuple[Any, dict[str, Any]]]) -> None:
        """Rows of the batch state from the envs' own reset results (obs, info, command, CoM)."""
        for i, (obs, env_info) in zip(rows, results, strict=True):
            if isinstance(obs, dict):
                for k, v in obs.items():
                    self._obs[k][i] = v
            else:
                self._obs[i] = obs
            for k, v in env_info.items():
                self._info[k][i] = v
            env = self.envs[i]
            self._command[i] = env._command
            self._com[i] = env.data.subtree_com[0]
            self._bad_count[i] = env._bad_count
            self._elapsed[i] = 0

    def _batched_info(self, info: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        mask = np.ones(self.num_envs, dtype=bool)
        out: dict[str, np.ndarray] = {}
        for k, v in info.items():
            out[k], out[f"_{k}"] = v, mask.copy()
        return out

    @staticmethod
    def _copy_obs(obs: Any) -> Any:
        return {k: v.copy() for k, v in obs.items()} if isinstance(obs, dict) else obs.copy()


def _masked_info(info: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    """``info`` for the envs of ``mask`` as Gymnasium batches it: zeros and False masks for the others."""
    out: dict[str, np.ndarray] = {}
    for k, v in info.items():
        out[k] = np.where(mask.reshape(-1, *[1] * (v.ndim - 1)), v, np.zeros_like(v))
        out[f"_{k}"] = mask.copy()
    return out


def _dtype(value: Any) -> Any:
    """The batch dtype Gymnasium's vector envs give an info value (``VectorEnv._add_info``)."""
    return value.dtype if isinstance(value, np.ndarray) else type(value)


def _row(obs: Any, i: int) -> Any:
    return {k: v[i].copy() for k, v in obs.items()} if isinstance(obs, dict) else obs[i].copy()


def _copy_rows(dst: Any, src: Any, mask: np.ndarray) -> None:
    if isinstance(dst, dict):
        for k in dst:
            dst[k][mask] = src[k][mask]
    else:
        dst[mask] = src[mask]
