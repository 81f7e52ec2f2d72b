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
        self.penetration.append(info["ground_penetration"])

    def summary(self, dt: float, rest_height: float) -> dict[str, float]:
        """Distance (m), mean speed along the command (m/s), heading error (deg), min CoM height /
        rest height, peak penetration (m), mean and peak total cable tension (N), peak cable tension (N)."""
        com = np.array(self.com)
        step = np.diff(com[:, :2], axis=0)
        cmd = np.array(self.command[:-1])
        duration = dt * len(step)
        along = float(np.sum(step * cmd, axis=1).sum()) / duration if duration else 0.0
        disp = com[-1, :2] - com[0, :2]
        mean_cmd = cmd.mean(axis=0) if len(cmd) else np.array([1.0, 0.0])
        cross = mean_cmd[0] * disp[1] - mean_cmd[1] * disp[0]
        heading_error = float(np.degrees(np.arctan2(cross, mean_cmd @ disp))) if np.linalg.norm(disp) > 1e-6 else float("nan")
        total = np.array(self.tension).sum(axis=1)
        return {
            "duration_s": duration,
            "distance_m": float(np.linalg.norm(disp)),
            "speed_along_command_m_s": along,
            "heading_error_deg": heading_error,
            "min_com_height_ratio": float(np.min(self.com_height)) / rest_height,
            "peak_penetration_m": float(np.max(self.penetration)),
            "mean_total_tension_N": float(total.mean()),
            "peak_total_tension_N": float(total.max()),
            "peak_cable_tension_N": float(np.max(self.tension)),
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
    render: bool = False,
    progress: bool = False,
) -> EpisodeRecord:
    """Roll ``policy`` in ``env`` until the episode ends (or ``max_steps``); record every step."""
    obs, info = env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset()
    rec = EpisodeRecord()
    rec.add(info)
    limit = max_steps or (env.spec.max_episode_steps if env.spec and env.spec.max_episode_steps else 1000)
    for _ in tqdm(range(limit), disable=not progress, desc="episode", unit="step"):
        action, _ = policy.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        rec.add(info)
        rec.rewards.append(float(reward))
        if render:
            rec.frames.append(env.render())
        if terminated or truncated:
            rec.terminated, rec.diverged = bool(terminated), bool(info["diverged"])
            break
    return rec
