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
    for cable in np.flatnonzero(rest >= hi - tol):  # may only shorten: sign(a) * u <= 0
        motor = np.flatnonzero(actuation[cable])
        for m in motor:
            if actuation[cable, m] > 0:
                u_hi[m] = 0.0
            else:
                u_lo[m] = 0.0
    for cable in np.flatnonzero(rest <= lo + tol):  # may only lengthen
        for m in np.flatnonzero(actuation[cable]):
            if actuation[cable, m] > 0:
                u_lo[m] = 0.0
            else:
                u_hi[m] = 0.0
    return u_lo, u_hi
