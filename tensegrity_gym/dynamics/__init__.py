"""Dynamics models for model-based control: a casadi point-mass model and MuJoCo itself."""

from .base import DynamicsModel

__all__ = ["DynamicsModel"]
