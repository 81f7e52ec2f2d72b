"""Load a saved policy: an SB3 run folder (written by ``training.rl``) or a BC / DAgger folder.

    from training.policies import load_policy
    p = load_policy("outputs/rl/ppo_SixBar-v0_seed0")
    env = gym.make(p.env_id, **p.env_kwargs)
    obs, _ = env.reset(seed=0)
    action, _ = p.predict(obs)          # raw observation in, action in the env's box out

The run folder holds ``model.zip``, ``env.json`` and, when the run normalised observations,
``vecnormalize.pkl``; ``predict`` applies those saved statistics (frozen) before the network.
Loading unpickles files: only load run folders you trust.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np


class Policy:
    """An SB3 model plus its frozen observation normalisation and the env it was trained on."""

    def __init__(self, model: Any, env_id: str, env_kwargs: dict[str, Any], algo: str,
                 vec_normalize: Any | None = None) -> None:  # fmt: skip
        self.model, self.env_id, self.env_kwargs, self.algo = model, env_id, dict(env_kwargs), algo
        self.vec_normalize = vec_normalize  # a VecNormalize without its venv (statistics only), or None
        self.observation_space, self.action_space = model.observation_space, model.action_space

    def normalize_obs(self, obs: np.ndarray | dict[str, np.ndarray]) -> np.ndarray | dict[str, np.ndarray]:
        """The observation (an array, or a dict of them for Dict spaces) as the network saw it in
        training (identity without VecNormalize)."""
        if isinstance(obs, dict):
            obs = {k: np.asarray(v, dtype=np.float32) for k, v in obs.items()}
        else:
            obs = np.asarray(obs, dtype=np.float32)
        return obs if self.vec_normalize is None else self.vec_normalize.normalize_obs(obs)

    def predict(self, obs: np.ndarray, state: tuple[np.ndarray, ...] | None = None,
                episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:  # fmt: skip
        """SB3-style ``(action, state)`` for one raw observation or a batch of them."""
        return self.model.predict(self.normalize_obs(obs), state, episode_start, deterministic)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action only (the expert-policy calling convention)."""
        return self.predict(obs)[0]

    def __repr__(self) -> str:
        norm = "with" if self.vec_normalize is not None else "without"
        return f"Policy({self.algo} on {self.env_id}, env_kwargs={self.env_kwargs}, {norm} VecNormalize)"


def load_policy(path: str | Path, device: str = "cpu") -> Any:
    """Load a saved policy: a ``training.rl`` run folder (or its ``model.zip``) or a BC / DAgger
    folder (``policy.pt``, from ``training.bc`` / ``training.dagger``).

    Either way the result has SB3-style ``predict(obs, state, episode_start, deterministic)`` and
    ``env_id`` / ``env_kwargs``.
    """
    import tensegrity_gym  # noqa: F401  (registers the envs, so gym.make(policy.env_id) works)

    path = Path(path)
    if path.name == "policy.pt" or (path / "policy.pt").is_file():
        from .bc import load_bc_policy

        return load_bc_policy(path)
    from stable_baselines3 import PPO, SAC

    folder = path.parent if path.suffix == ".zip" else path
    if not folder.is_dir():
        raise FileNotFoundError(f"no policy folder at {folder} (expected policy.pt from BC/DAgger, "
                                "or model.zip + env.json from training.rl)")
    model_file, info_file, norm_file = folder / "model.zip", folder / "env.json", folder / "vecnormalize.pkl"
    for f in (model_file, info_file):
        if not f.is_file():
            raise FileNotFoundError(f"{folder} is not a training.rl run folder: {f.name} is missing")
    try:
        info = json.loads(info_file.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{info_file} is not valid JSON: {exc}") from exc
    missing = [k for k in ("env_id", "env_kwargs", "algo") if k not in info]
    if missing:
        raise ValueError(f"{info_file} lacks {', '.join(missing)}")
    algos = {"ppo": PPO, "sac": SAC}
    if info["algo"] not in algos:
        raise ValueError(f"{info_file}: unknown algo {info['algo']!r} (known: {', '.join(algos)})")
    model = algos[info["algo"]].load(model_file, device=device)
    vec_normalize = None
    if norm_file.is_file():
        with norm_file.open("rb") as fh:
            vec_normalize = pickle.load(fh)  # statistics only: VecNormalize.__setstate__ leaves venv None
        vec_normalize.training = False
    policy = Policy(model, info["env_id"], info["env_kwargs"], info["algo"], vec_normalize)
    if "residual" in info:  # a correction on top of the base policy kept in the run folder (training.residual)
        from .residual import ResidualPolicy

        return ResidualPolicy(policy, load_policy(folder / info["residual"]["base"], device), info["residual"]["scale"])
    return policy
