"""Box-constrained QP of one iLQR knot, compiled (numba): ``min 1/2 x'Hx + g'x, lo <= x <= hi``.

The projected-Newton method of Tassa, Mansard & Todorov 2014 ("Control-limited differential dynamic
programming", Alg. 1): each iteration fixes the clamped set (an input on a bound with the gradient
pushing outward), takes the Newton step on the free set with a projected Armijo line search, and
stops when the free gradient or the relative improvement falls below ``tol``, or when a full unclipped
Newton step leaves the free set unchanged (the KKT conditions then hold).

Why our own compiled loops: the problems are small (m = 6..48 inputs) and solved 20 times per
receding-horizon update, one after the other in the Riccati recursion. Written with numpy, an update
spent ~5 ms of its ~18 ms in the ~60 small array calls per knot (issue 27's profile); as loops
compiled by numba the same algorithm takes a few microseconds per knot. The free block is factored
by Cholesky and solved, never inverted.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _cholesky(H: np.ndarray, idx: np.ndarray, n: int, L: np.ndarray) -> bool:
    """Lower Cholesky factor of ``H[idx[:n]][:, idx[:n]]`` into ``L[:n, :n]``; False if not positive definite."""
    for j in range(n):
        s = H[idx[j], idx[j]]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:  # (NaN included)
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = H[idx[i], idx[j]]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return True


@njit(cache=True)
def _solve(L: np.ndarray, n: int, b: np.ndarray) -> None:
    """``b[:n] <- (L L')^-1 b[:n]`` in place (forward, then back substitution)."""
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * b[k]
        b[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= L[k, i] * b[k]
        b[i] = s / L[i, i]


@njit(cache=True)
def _free_set(x, grad, lo, hi, free) -> int:
    """``free[i]``: input ``i`` is not clamped (on a bound with the gradient pushing outward); their count."""
    n = 0
    for i in range(x.shape[0]):
        free[i] = not ((x[i] <= lo[i] and grad[i] > 0.0) or (x[i] >= hi[i] and grad[i] < 0.0))
        n += free[i]
    return n


@njit(cache=True)
def _gradient(H, g, x, grad) -> None:
    """``grad <- g + H x``."""
    m = g.shape[0]
    for i in range(m):
        s = g[i]
        for j in range(m):
            s += H[i, j] * x[j]
        grad[i] = s


@njit(cache=True)
def _value(H, g, x) -> float:
    """``g'x + 1/2 x'Hx``."""
    m = g.shape[0]
    f = 0.0
    for i in range(m):
        s = 0.0
        for j in range(m):
            s += H[i, j] * x[j]
        f += x[i] * (g[i] + 0.5 * s)
    return f


@njit(cache=True)
def solve_box_qp(H, g, lo, hi, x0, max_iter, tol, armijo, step_dec, min_step):
    """The box QP from the warm start ``x0`` (m,). Returns ``(x, free, L, n_factored, ok)``: the solution,
    the boolean free set at it, the Cholesky factor ``L[:n, :n]`` of ``H`` on that free set (``n_factored``
    = -1 when the last factor was of another set), and False when a free block was not positive definite."""
    m = g.shape[0]
    x = np.minimum(np.maximum(x0, lo), hi)
    grad = np.empty(m)
    _gradient(H, g, x, grad)
    free, free_new, factored = np.empty(m, np.bool_), np.empty(m, np.bool_), np.zeros(m, np.bool_)
    idx, cidx = np.empty(m, np.int64), np.empty(m, np.int64)
    L = np.zeros((m, m))
    rhs, search, xn = np.empty(m), np.empty(m), np.empty(m)
    n_free = _free_set(x, grad, lo, hi, free)
    n_factored = -1
    have_f = False
    f = 0.0
    for _ in range(max_iter):
        if n_free == 0:
            break
        nf, nc, gnorm = 0, 0, 0.0
        for i in range(m):
            if free[i]:
                idx[nf] = i
                nf += 1
                gnorm += grad[i] * grad[i]
            else:
                cidx[nc] = i
                nc += 1
        if math.sqrt(gnorm) < tol:
            break
        same = n_factored >= 0
        if same:
            for i in range(m):
                if free[i] != factored[i]:
                    same = False
                    break
        if not same:
            if not _cholesky(H, idx, nf, L):
                return x, free, L, -1, False
            factored[:] = free
            n_factored = nf
        # Newton step to the minimiser over the free set, the clamped inputs held where they are
        for a in range(nf):
            i = idx[a]
            s = g[i]
            for b in range(nc):
                s += H[i, cidx[b]] * x[cidx[b]]
            rhs[a] = -s
        _solve(L, nf, rhs)
        search[:] = 0.0
        for a in range(nf):
            search[idx[a]] = rhs[a] - x[idx[a]]
        sdotg = 0.0
        for i in range(m):
            sdotg += search[i] * grad[i]
        if sdotg >= 0.0:
            break
        if not have_f:
            f = _value(H, g, x)
            have_f = True
        step = 1.0
        while True:
            for i in range(m):
                xn[i] = min(max(x[i] + step * search[i], lo[i]), hi[i])
            fn = _value(H, g, xn)
            if (fn - f) / (step * sdotg) >= armijo:
                break
            step *= step_dec
            if step < min_step:
                xn[:] = x
                fn = f
                break
        exact = step == 1.0
        if exact:
            for i in range(m):
                if xn[i] != x[i] + search[i]:
                    exact = False
                    break
        improvement = f - fn
        x[:] = xn
        f = fn
        _gradient(H, g, x, grad)
        n_new = _free_set(x, grad, lo, hi, free_new)
        unchanged = True
        for i in range(m):
            if free_new[i] != free[i]:
                unchanged = False
                break
        free[:] = free_new
        n_free = n_new
        if improvement <= tol * (1.0 + abs(f)) or (exact and unchanged):
            break
    if n_factored >= 0:
        for i in range(m):
            if free[i] != factored[i]:
                n_factored = -1
                break
    return x, free, L, n_factored, True


@njit(cache=True)
def knot_policy(Quu, Qu, Qux, dlo, dhi, warm, max_iter, tol, armijo, step_dec, min_step):
    """Feed-forward ``k`` (m,) and feedback ``K`` (m, n) of one knot: ``k`` solves the box QP of
    ``(Quu, Qu)`` within ``[dlo, dhi]`` from ``warm``, the clamped rows of ``K`` are zero and the free
    rows ``-Quu_ff^-1 Qux_f``. Returns ``(k, K, ok)``; ok is False when ``Quu`` is not positive
    definite on the free inputs."""
    m, n = Qux.shape
    k, free, L, n_factored, ok = solve_box_qp(Quu, Qu, dlo, dhi, warm, max_iter, tol, armijo, step_dec, min_step)
    K = np.zeros((m, n))
    if not ok:
        return k, K, False
    idx = np.empty(m, np.int64)
    nf = 0
    for i in range(m):
        if free[i]:
            idx[nf] = i
            nf += 1
    if nf == 0:
        return k, K, True
    if n_factored < 0 and not _cholesky(Quu, idx, nf, L):
        return k, K, False
    # K_f = -(L L')^-1 Qux_f, all columns at once (the inner loops run along rows of K: vectorised)
    Kf = np.empty((nf, n))
    for a in range(nf):
        Kf[a] = -Qux[idx[a]]
    for i in range(nf):
        for c in range(i):
            Kf[i] -= L[i, c] * Kf[c]
        Kf[i] /= L[i, i]
    for i in range(nf - 1, -1, -1):
        for c in range(i + 1, nf):
            Kf[i] -= L[c, i] * Kf[c]
        Kf[i] /= L[i, i]
    for a in range(nf):
        K[idx[a]] = Kf[a]
    return k, K, True
