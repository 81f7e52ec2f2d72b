"""Model-based expert controllers (iLQR, MPC, LQR tracking) and demonstration generation.

Planned in the experts issue; the package is installed with the project so that imports resolve.
"""
