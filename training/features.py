"""The BC policies' input layer as torch modules: observation -> command frame -> standardised features.

:class:`CommandFrame` is what :mod:`training.bc` trains through; :class:`CommandFrameExtractor` is
the same layer as an SB3 features extractor, so PPO can start from a BC network
(``tensegrity-gym train-rl --init-from-bc PATH``) and see exactly the inputs the BC network saw.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor


class CommandFrame(torch.nn.Module):
    """(B, d) observations -> (B, d - 2) features: world 3-vectors turned so the command is +x, command
    dropped, then ``(x - mean) / std``. ``layout``: the env's ``obs_layout()`` as {name: (start, stop)}."""

    def __init__(self, layout: dict[str, tuple[int, int]], mean: Any, std: Any) -> None:
        super().__init__()
        from .bc import vector_slices

        slices = {k: slice(*v) if not isinstance(v, slice) else v for k, v in layout.items()}
        xi = np.concatenate([np.arange(s.start, s.stop, 3) for s in vector_slices(slices)])
        cmd = slices["command"].start
        self.cmd = cmd
        self.register_buffer("xi", torch.as_tensor(xi, dtype=torch.long))
        self.register_buffer("yi", torch.as_tensor(xi + 1, dtype=torch.long))
        size = max(sl.stop for sl in slices.values())
        self.register_buffer("keep", torch.as_tensor(np.delete(np.arange(size), [cmd, cmd + 1])))
        self.register_buffer("mean", torch.as_tensor(np.asarray(mean), dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(np.asarray(std), dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        c, s = obs[:, self.cmd : self.cmd + 1], obs[:, self.cmd + 1 : self.cmd + 2]
        x, y = obs[:, self.xi], obs[:, self.yi]
        out = obs.clone()
        out[:, self.xi] = c * x + s * y
        out[:, self.yi] = c * y - s * x
        return ((out[:, self.keep] - self.mean) / self.std).to(torch.float32)


class CommandFrameExtractor(BaseFeaturesExtractor):
    """SB3 features extractor wrapping :class:`CommandFrame` (statistics frozen from the BC data)."""

    def __init__(self, observation_space: gym.spaces.Box, layout: dict[str, tuple[int, int]], mean: list[float],
                 std: list[float]) -> None:  # fmt: skip
        super().__init__(observation_space, features_dim=len(mean))
        self.frame = CommandFrame(layout, mean, std)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return self.frame(observations)
