"""Gymnasium environments."""

from .tensegrity import TensegrityEnv

__all__ = ["TensegrityEnv"]
