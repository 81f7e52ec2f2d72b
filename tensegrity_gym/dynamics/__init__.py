"""Dynamics models for model-based control: a casadi point-mass model and MuJoCo itself."""

from .base import DynamicsModel

__all__ = ["DynamicsModel", "PointMassModel"]


def __getattr__(name: str):
    if name == "PointMassModel":  # imported on use: casadi is an optional dependency ([experts])
        from .point_mass import PointMassModel

        return PointMassModel
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
