"""Run one episode with any SB3-style policy and summarise it (the numbers every report uses)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from tqdm import tqdm


class Policy(Protocol):
    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = True) -> tuple[np.ndarray, Any]: ...


@dataclass
class EpisodeRecord:
    """Per-step traces of one episode; arrays have one row per step (reset included)."""

    com: list[np.ndarray] = field(default_factory=list)
    com_height: list[float] = field(default_factory=list)
    command: list[np.ndarray] = field(default_factory=list)
    tension: list[np.ndarray] = field(default_factory=list)
    rest: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    penetration: list[float] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)
    terminated: bool = False
    diverged: bool = False

    def add(self, info: dict[str, Any]) -> None:
        self.com.append(info["com_position"])
        self.com_height.append(info["com_height"])
        self.command.append(info["command"])
        self.tension.append(info["cable_tensions"])
        self.rest.append(info["rest_lengths"])
        self.penetration.append(info["ground_penetration"])

    def summary(self, env: gym.Env, motor_efficiency: float = 0.65) -> dict[str, float]:
        """Metrics of the episode (SI units unless the key says otherwise).

        Cost of transport = electrical energy / (mass x distance), J/(m kg). Power model: a
        motor's line force is the net tension on its spool (for a paired motor, tension of the
        cable it shortens minus that of its partner, thesis sec. 4.9.3); its mechanical power is
        |force x reel speed|, drawn at ``motor_efficiency`` (65 % as in the thesis), no regeneration.
        """
        u = env.unwrapped
        dt, rest_height = u.dt, u.rest_com_height
        com = np.array(self.com)
        step = np.diff(com[:, :2], axis=0)
        cmd = np.array(self.command[:-1])
        duration = dt * len(step)
        along = float(np.sum(step * cmd, axis=1).sum()) / duration if duration else 0.0
        disp = com[-1, :2] - com[0, :2]
        mean_cmd = cmd.mean(axis=0) if len(cmd) else np.array([1.0, 0.0])
        cross = mean_cmd[0] * disp[1] - mean_cmd[1] * disp[0]
        moved = np.linalg.norm(disp) > 1e-6
        heading_error = float(np.degrees(np.arctan2(cross, mean_cmd @ disp))) if moved else float("nan")
        tension = np.array(self.tension)
        total = tension.sum(axis=1)
        actuated = u.topology.actuated_cables
        neutral = u.rest.rest_lengths[actuated]
        deviation = np.abs(np.array(self.rest)[:, actuated] - neutral).max()
        energy = 0.0
        if self.actions:
            force = tension[1:, actuated] @ u.topology.actuation[actuated]  # (T, M) net spool force, N
            speed = np.clip(np.array(self.actions), -1, 1) * u.params.max_cable_speed  # (T, M) m/s
            energy = float(np.abs(force * speed).sum() * dt / motor_efficiency)
        path = float(np.linalg.norm(step, axis=1).sum())
        mass = float(u.physics.total_mass)
        return {
            "duration_s": duration,
            "distance_m": float(np.linalg.norm(disp)),
            "speed_along_command_m_s": along,
            # Thesis Table 4.4 convention: speed / (rod length x max cable speed), all in cm (1/cm).
            "normalized_speed": (100 * along) / (100 * u.params.rod_length * 100 * u.params.max_cable_speed),
            "heading_error_deg": heading_error,
            "min_com_height_ratio": float(np.min(self.com_height)) / rest_height,
            "max_rest_deviation_m": float(deviation),
            "peak_penetration_m": float(np.max(self.penetration)),
            "mean_total_tension_N": float(total.mean()),
            "peak_total_tension_N": float(total.max()),
            "peak_cable_tension_N": float(tension.max()),
            "energy_J": energy,
            "cost_of_transport_J_per_m_kg": energy / (mass * path) if path > 1e-6 else float("nan"),
            "return": float(np.sum(self.rewards)),
            "terminated": float(self.terminated),
            "diverged": float(self.diverged),
        }


def run_episode(
    env: gym.Env,
    policy: Policy,
    seed: int | None = None,
    options: dict | None = None,
    max_steps: int | None = None,
    render_every: int = 0,
    progress: bool = False,
) -> EpisodeRecord:
    """Roll ``policy`` in ``env`` until the episode ends (or ``max_steps``); record every step.

    ``render_every=n`` keeps ``env.render()`` frames of the reset and every n-th step (0: none).
    """
    obs, info = env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset()
    rec = EpisodeRecord()
    rec.add(info)
    if render_every:
        rec.frames.append(env.render())
    limit = max_steps or (env.spec.max_episode_steps if env.spec and env.spec.max_episode_steps else 1000)
    for i in tqdm(range(limit), disable=not progress, desc="episode", unit="step"):
        action, _ = policy.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        rec.add(info)
        rec.actions.append(np.asarray(action, dtype=float))
        rec.rewards.append(float(reward))
        if render_every and (i + 1) % render_every == 0:
            rec.frames.append(env.render())
        if terminated or truncated:
            rec.terminated, rec.diverged = bool(terminated), bool(info["diverged"])
            break
    return rec
