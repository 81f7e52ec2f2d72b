"""SB3 callbacks of our own (the rest come from ``stable_baselines3.common.callbacks``)."""

from __future__ import annotations

import torch
from stable_baselines3.common.callbacks import BaseCallback


class CriticWarmup(BaseCallback):
    """Freeze the actor (policy layers, action layer, exploration std) for the first ``steps``
    timesteps, so the critic learns the returns of the policy it was handed (e.g. from
    ``--init-from-bc``) before PPO moves it. Frozen parameters get no gradient, so the optimiser
    leaves them unchanged."""

    def __init__(self, steps: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.steps, self.frozen = int(steps), False

    def _actor(self) -> list[torch.nn.Parameter]:
        p = self.model.policy
        extra = [p.log_std] if isinstance(getattr(p, "log_std", None), torch.nn.Parameter) else []
        return [*p.mlp_extractor.policy_net.parameters(), *p.action_net.parameters(), *extra]

    def _set(self, trainable: bool) -> None:
        for param in self._actor():
            param.requires_grad_(trainable)
        self.frozen = not trainable

    def _on_training_start(self) -> None:
        self._set(False)

    def _on_rollout_start(self) -> None:
        if self.frozen and self.num_timesteps >= self.steps:
            self._set(True)
            print(f"critic warm-up done at {self.num_timesteps} timesteps: the actor trains from now on")

    def _on_step(self) -> bool:
        return True
