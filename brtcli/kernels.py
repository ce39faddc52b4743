"""Numba kernels of the HJI solver: ghost-cell fill and one fused Runge-Kutta stage.

Arrays are float32, C-ordered, padded with GHOST = 2 layers per side on every axis and passed
flat (1-D views) so a stencil along axis a is an offset of m * stride_a. One stage computes, per
grid node and in one pass (no temporaries):

    p-_a, p+_a   one-sided derivatives on every axis (first order, or ENO2)
    H            sum of the per-axis exact Godunov fluxes (dynamics.godunov_term)
    V'           w * base + (1 - w) * (src + dt * min(0, H))    the tube: V never increases
    V'           max(V', k)                                     the avoid constraint
    tw           first tau at which V crosses 0, interpolated inside the step (final stage)

The derivative stencil is written once in 1-D (``one_sided``) and applied along each axis.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .dynamics import fmax, fmin, godunov_term

# No 'ninf'/'nnan': +inf is a real value here (time windows never reached).
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}
GHOST = 2
_ZERO = np.float32(0.0)
_ONE = np.float32(1.0)
_TWO = np.float32(2.0)


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _eno_pick(a, b):
    return a if abs(a) <= abs(b) else b


@njit(cache=True, inline="always", fastmath=FASTMATH)
def one_sided(fm2, fm1, f0, fp1, fp2, inv_dx, eno):
    """(D-, D+) at the centre node from 5 consecutive values.

    eno = 0 gives first-order differences; eno = 1/2 adds the ENO2 correction (the second
    difference of smaller magnitude). A weight rather than a branch keeps the loop vectorisable.
    """
    dm = (f0 - fm1) * inv_dx
    dp = (fp1 - f0) * inv_dx
    d2m = fm2 - _TWO * fm1 + f0
    d2c = fm1 - _TWO * f0 + fp1
    d2p = f0 - _TWO * fp1 + fp2
    dm += eno * inv_dx * _eno_pick(d2m, d2c)
    dp -= eno * inv_dx * _eno_pick(d2c, d2p)
    return dm, dp


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def fill_ghosts(flat, padded_shape):
    """Linear extrapolation of the two edge nodes into the ghost layers of every axis."""
    n = padded_shape
    for a in range(4):
        outer = 1
        for b in range(a):
            outer *= n[b]
        inner = 1
        for b in range(a + 1, 4):
            inner *= n[b]
        m = n[a]
        for o in prange(outer):
            base = o * m * inner
            for i in range(inner):
                lo0 = flat[base + GHOST * inner + i]
                lo1 = flat[base + (GHOST + 1) * inner + i]
                hi0 = flat[base + (m - GHOST - 1) * inner + i]
                hi1 = flat[base + (m - GHOST - 2) * inner + i]
                for g in range(1, GHOST + 1):
                    flat[base + (GHOST - g) * inner + i] = lo0 - g * (lo1 - lo0)
                    flat[base + (m - GHOST - 1 + g) * inner + i] = hi0 + g * (hi0 - hi1)


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def hji_stage(src, base, out, k, tw, c_neg, c_pos, inv_dx, shape, dt, w_base, order, tau, record):
    """One fused stage of TVD Runge-Kutta for V_tau = min(0, H), V >= k (see module doc).

    src, base, out, k: flat padded arrays (out may alias base, never src); tw: flat, unpadded.
    c_neg, c_pos: (4, n_max) Hamiltonian coefficients; s-axis terms use the paired speed index.
    """
    n0, n1, n2, n3 = shape
    st2 = n3 + 2 * GHOST
    st1 = (n2 + 2 * GHOST) * st2
    st0 = (n1 + 2 * GHOST) * st1
    ix0, ix1, ix2, ix3 = inv_dx[0], inv_dx[1], inv_dx[2], inv_dx[3]
    eno = np.float32(0.5) if order >= 2 else _ZERO
    dt = np.float32(dt)
    w_base = np.float32(w_base)
    w_src = _ONE - w_base
    for i0 in prange(n0):
        for i1 in range(n1):
            cn0 = c_neg[0, i1]
            cp0 = c_pos[0, i1]
            cn1 = c_neg[1, i1]
            cp1 = c_pos[1, i1]
            for i2 in range(n2):
                row = (i0 + GHOST) * st0 + (i1 + GHOST) * st1 + (i2 + GHOST) * st2 + GHOST
                trow = ((i0 * n1 + i1) * n2 + i2) * n3
                for i3 in range(n3):
                    c = row + i3
                    f0 = src[c]
                    dm0, dp0 = one_sided(src[c - 2 * st0], src[c - st0], f0, src[c + st0],
                                         src[c + 2 * st0], ix0, eno)
                    dm1, dp1 = one_sided(src[c - 2 * st1], src[c - st1], f0, src[c + st1],
                                         src[c + 2 * st1], ix1, eno)
                    dm2, dp2 = one_sided(src[c - 2 * st2], src[c - st2], f0, src[c + st2],
                                         src[c + 2 * st2], ix2, eno)
                    dm3, dp3 = one_sided(src[c - 2], src[c - 1], f0, src[c + 1], src[c + 2],
                                         ix3, eno)
                    h = godunov_term(dm0, dp0, cn0, cp0)
                    h += godunov_term(dm1, dp1, cn1, cp1)
                    h += godunov_term(dm2, dp2, c_neg[2, i3], c_pos[2, i3])
                    h += godunov_term(dm3, dp3, c_neg[3, i3], c_pos[3, i3])
                    old = base[c]
                    new = w_base * old + w_src * (f0 + dt * fmin(h, _ZERO))
                    new = fmax(new, k[c])
                    if record and old > _ZERO and new <= _ZERO:
                        tw[trow + i3] = tau + dt * old / (old - new)
                    out[c] = new


def padded_zeros(padded_shape) -> np.ndarray:
    """A zeroed flat float32 array for a padded grid."""
    return np.zeros(int(np.prod(padded_shape)), dtype=np.float32)
