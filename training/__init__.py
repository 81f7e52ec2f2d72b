"""Behaviour cloning, DAgger and SB3 baselines on tensegrity-gym environments.

Planned in the imitation-learning and RL issues; the package is installed with the project.
"""
