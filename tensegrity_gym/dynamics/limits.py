"""Rest-length limits seen from the motors (thesis sec. 4.7.4: clip inputs at active bounds)."""

from __future__ import annotations

import numpy as np


def input_bounds(
    rest: np.ndarray, lo: np.ndarray, hi: np.ndarray, actuation: np.ndarray, tol: float = 1e-9
) -> tuple[np.ndarray, np.ndarray]:
    """Per-motor bounds within [-1, 1] so that no rest length at a bound is driven past it.

    Args:
        rest: (A,) rest lengths of the actuated cables (m); ``lo``, ``hi``: their bounds (m).
        actuation: (A, M) motor-to-cable rate map; each cable is driven by at most one motor.
    Returns:
        (M,) lower and upper motor bounds.
    """
    u_lo, u_hi = -np.ones(actuation.shape[1]), np.ones(actuation.shape[1])
    # side +1: at the upper bound, the cable may only shorten; -1: at the lower, only lengthen.
    at_bound = [(c, 1.0) for c in np.flatnonzero(rest >= hi - tol)]
    at_bound += [(c, -1.0) for c in np.flatnonzero(rest <= lo + tol)]
    for cable, side in at_bound:
        for m in np.flatnonzero(actuation[cable]):
            if side * actuation[cable, m] > 0:  # a positive input would push it past its bound
                u_hi[m] = 0.0
            else:
                u_lo[m] = 0.0
    return u_lo, u_hi
