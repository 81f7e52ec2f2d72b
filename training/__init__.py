"""Learning on tensegrity-gym environments: behaviour cloning (``training.bc``), DAgger
(``training.dagger``), SB3 RL baselines (``training.rl``), evaluation (``training.evaluate``) and
policy loading (:func:`load_policy`).
"""

from __future__ import annotations

from typing import Any


def load_policy(path: str, **kwargs: Any):
    """Load a saved policy run folder; see :func:`training.policies.load_policy`."""
    from .policies import load_policy as _load

    return _load(path, **kwargs)


__all__ = ["load_policy"]
