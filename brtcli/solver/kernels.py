"""Numba kernels of the HJI solver: ghost layers, activity masks and one fused Runge-Kutta stage.

Arrays are float32, C-ordered, padded with ``ghost`` layers per side on every axis (2 for first
order and ENO2, 3 for WENO5) and passed flat (1-D views), so a stencil along axis a is an offset
of m * stride_a. One stage computes, per grid node and in one pass (no temporaries):

    p-_a, p+_a   one-sided derivatives (first order, ENO2 or WENO5)
    H            sum of the per-axis exact Godunov fluxes: v * p+ on the position axes (the
                 term is linear with v >= 0, so Godunov is upwinding and needs p+ only); on the
                 speed axes the upwind form min/max over the input bounds (dynamics.upwind_min,
                 upwind_max), or the reference form dynamics.godunov_term
    V'           w * base + (1 - w) * (src + dt * min(0, H))    the tube: V never increases
    V'           max(V', k)                                     the avoid constraint
    tw           first tau at which V crosses 0, interpolated inside the step (final stage)

**Work skipping (exact).** The grid is cut into *rows* (one (i0, i1, i2), all of i3). A stage
computes, per row, one interval [lo, hi) of i3 (its activity) and reports the interval from the
first to the last computed node that changed (bitwise-equal floats count as unchanged). The
scheme is explicit and time-invariant, so at a constant step a node's new value is the same
function of the same inputs as in the previous step: when nothing within its stencil changed,
its value does not change either, and the stored value is already the result. ``dilate`` grows
the change intervals by the stencil radius (a cross: the rows within +-radius along axes 0-2,
+-radius nodes along axis 3) into the bounding interval of the nodes whose inputs may have
changed. The march (march.py) computes every node in a step whose length differs from the
previous step's, and in the first step.

Both goals are marched in the same kernel calls: the intervals of goal 2 follow those of goal 1
in one array (entry ``g * n_rows + row``), and one parallel loop runs over chunks of about equal
work of the active entries of both. Likewise each array the stage reads or writes holds both
goals, goal 2's after goal 1's (a *goal pair*, ``goal_pair``), so the kernels never choose
between arrays: Numba then finds no aliases among a parallel loop's arguments and declares them
``noalias``, and LLVM vectorises the stage's loops without run-time overlap checks
(``hji_stage`` checks that promise).

**Prefetch.** The stage kernels prefetch the lines a row is the first to touch
(``_prefetch_entry``; two entries ahead, WENO5: each entry of a batch as it is listed): on
grids larger than the caches the rows otherwise wait on memory for them (docs/solver.md,
"Tenth release"). A prefetch changes no value.

**WENO5 in batches.** The WENO5 kernels compute H for a batch of rows in one loop over
16-node blocks and one over 8-node tails, then update each row (``_chunk_weno``;
docs/solver.md, "Eleventh release"): a loop started per row cost as much as the arithmetic.
"""

from __future__ import annotations

import functools

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from brtcli.model.dynamics import fmax, fmin, godunov_term, upwind_max, upwind_min

# No 'ninf'/'nnan': +inf is a real value here (time windows never reached, flux identities).
# No 'reassoc': every sum and product is evaluated in the order written, so a node's value does
# not depend on how LLVM arranges the code around it (with 'reassoc', rearranging the WENO5
# loops changed rounding at half the nodes); it cost no measured speed (docs/solver.md,
# "Eleventh release").
FASTMATH = {"nsz", "arcp", "contract", "afn"}
_ZERO = np.float32(0.0)
_ONE = np.float32(1.0)
_TWO = np.float32(2.0)
_HALF = np.float32(0.5)
_WENO_EPS = np.float32(1e-6)

# Rows of the coefficient table passed to the stage kernel (float32, shape (N_COEF, n_max)).
C_V1, C_V2 = 0, 1  # position-axis coefficients v1 (by i1) and v2 (by i3)
C_U = 2  # 2..6: control (v1) axis upwind table by i1: lo+, lo-, hi+, hi-, z
C_D = 7  # 7..11: disturbance (v2) axis upwind table by i3
C_REF = 12  # 12, 13: c_neg, c_pos of the v1 axis (by i1); 14, 15: of the v2 axis (by i3)
N_COEF = 16


# -- 1-D derivative stencils ------------------------------------------------------------------

@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _eno_pick(a, b):
    return a if abs(a) <= abs(b) else b


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def one_sided(fm2, fm1, f0, fp1, fp2, inv_dx, eno):
    """(D-, D+) at the centre node from 5 consecutive values.

    First-order one-sided differences; with ``eno`` (a compile-time constant at each call site,
    so the branch folds away) plus the ENO2 correction: half the second difference of smaller
    magnitude.
    """
    dm = (f0 - fm1) * inv_dx
    dp = (fp1 - f0) * inv_dx
    if eno:
        d2m = fm2 - _TWO * fm1 + f0
        d2c = fm1 - _TWO * f0 + fp1
        d2p = f0 - _TWO * fp1 + fp2
        dm += _HALF * inv_dx * _eno_pick(d2m, d2c)
        dp -= _HALF * inv_dx * _eno_pick(d2c, d2p)
    return dm, dp


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def forward(fm1, f0, fp1, fp2, inv_dx, eno):
    """D+ alone (first order, or ENO2 with ``eno``): the upwind derivative of an axis whose
    Hamiltonian term is c * p with c >= 0 (a position axis: s' = v >= 0), where the Godunov flux
    is exactly c * D+."""
    dp = (fp1 - f0) * inv_dx
    if eno:
        dp -= _HALF * inv_dx * _eno_pick(fm1 - _TWO * f0 + fp1, f0 - _TWO * fp1 + fp2)
    return dp


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def weno5_reference(d1, d2, d3, d4, d5):
    """WENO5 (Jiang-Shu weights, as in Osher & Fedkiw ch. 3.4) of five consecutive first
    differences, already divided by dx, ordered from the far upwind side: for D- at node i,
    d_k = D-f at i-3+k; for D+, d_k = D+f at i+3-k. The textbook form (weights
    alpha_k = c_k / S_k^2, four divisions): what the reference kernels
    (``Solver(reference_flux=True)``) use and the tests compare ``weno5_pair`` with."""
    phi1 = d1 * np.float32(1.0 / 3.0) - d2 * np.float32(7.0 / 6.0) + d3 * np.float32(11.0 / 6.0)
    phi2 = d3 * np.float32(5.0 / 6.0) - d2 * np.float32(1.0 / 6.0) + d4 * np.float32(1.0 / 3.0)
    phi3 = d3 * np.float32(1.0 / 3.0) + d4 * np.float32(5.0 / 6.0) - d5 * np.float32(1.0 / 6.0)
    c13 = np.float32(13.0 / 12.0)
    q = np.float32(0.25)
    a = d1 - _TWO * d2 + d3
    b = d1 - np.float32(4.0) * d2 + np.float32(3.0) * d3
    s1 = c13 * a * a + q * b * b
    a = d2 - _TWO * d3 + d4
    b = d2 - d4
    s2 = c13 * a * a + q * b * b
    a = d3 - _TWO * d4 + d5
    b = np.float32(3.0) * d3 - np.float32(4.0) * d4 + d5
    s3 = c13 * a * a + q * b * b
    s1 += _WENO_EPS
    s2 += _WENO_EPS
    s3 += _WENO_EPS
    a1 = np.float32(0.1) / (s1 * s1)
    a2 = np.float32(0.6) / (s2 * s2)
    a3 = np.float32(0.3) / (s3 * s3)
    return (a1 * phi1 + a2 * phi2 + a3 * phi3) / (a1 + a2 + a3)


# The fast WENO5 (Jiang & Peng 2000, "Weighted ENO schemes for Hamilton-Jacobi equations",
# eq. 2.11-2.13): the same Jiang-Shu weights and candidates as ``weno5_reference``, rearranged
# as the middle candidate plus a correction in the second differences q, so the two one-sided
# derivatives at a node share their differences and two of their six squared terms. Inputs are
# raw values of V and the result is 6 dx D (the kernel folds 1 / (6 dx) into the flux
# coefficients); the smoothness indicators come out in derivative units, as
# k3 (k13 t^2 + r^2) + eps with k13 = 13 / 3 and k3 = 1 / (4 dx^2) (``weno5_factors``), so
# epsilon and the float32 range are those of the textbook form. Derivation: docs/solver.md,
# "WENO5 in Jiang-Peng form" and "Thirteenth release".
_THREE = np.float32(3.0)


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _jp_correction(x2, y3, s0, s1, s2):
    """6 times the correction of one side, 6 (omega_0 x / 3 + omega_2 y / 6) = (u_0 2x +
    u_2 3y) / (u_0 + 6 u_1 + 3 u_2), with x2 = 2 x, y3 = 3 y: the Jiang-Shu weights c_k / S_k^2
    (c = 0.1, 0.6, 0.3) times the common factor 10 (S_0 S_1 S_2)^2, so one division normalises
    them. Range: S_k >= eps = 1e-6, so the scaled weights are >= 1e-24 (float32 normal); they
    overflow only for slopes of several thousand (finite in the tests up to about 4,000; the
    slopes of V here are of order 1 per metre and t_max per m/s)."""
    w0 = s1 * s2
    w1 = s0 * s2
    w2 = s0 * s1
    u0 = w0 * w0
    u2 = w2 * w2
    total = u0 + np.float32(6.0) * (w1 * w1) + _THREE * u2
    return (u0 * x2 + u2 * y3) / total


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _indicator(t, r, k13, k3):
    """A smoothness indicator k3 (k13 t^2 + r^2) + eps (t, r: combinations of second
    differences of raw values; ``weno5_factors``)."""
    return k3 * (k13 * t * t + r * r) + _WENO_EPS


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _jp_side(a, b, c, d, p_bc, p_cd, y3, k13, k3):
    """6 dx times the Jiang-Peng correction of one side, from its second differences
    (a, b, c, d), ordered from the far upwind side, with its k13 (b - c)^2 and k13 (c - d)^2
    terms given (``p_bc``, ``p_cd``: the two sides of a node share them) and y3 = 3 (b - 2c + d)."""
    s0 = _indicator(a - b, a - _THREE * b, k13, k3)
    r = b + c
    s1 = k3 * (p_bc + r * r) + _WENO_EPS
    r = _THREE * c - d
    s2 = k3 * (p_cd + r * r) + _WENO_EPS
    return _jp_correction(_TWO * (a - _TWO * b + c), y3, s0, s1, s2)


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def weno5_pair(fm3, fm2, fm1, f0, fp1, fp2, fp3, k13, k3):
    """WENO5 (D-, D+) times 6 dx at the centre of 7 consecutive values f[i-3] .. f[i+3]
    (``k13``, ``k3``: ``weno5_factors`` of the axis). Equal in real arithmetic to 6 dx times
    ``weno5_reference`` of the first differences / dx (tested to float32 rounding)."""
    dm3, dm2, dm1 = fm2 - fm3, fm1 - fm2, f0 - fm1  # first differences D_j = f[j+1] - f[j]
    d0, d1, d2 = fp1 - f0, fp2 - fp1, fp3 - fp2
    qm2, qm1, q0, q1, q2 = dm2 - dm3, dm1 - dm2, d0 - dm1, d1 - d0, d2 - d1  # second differences
    y3 = _THREE * (qm1 - _TWO * q0 + q1)  # the same for both sides
    t = qm1 - q0
    pm = k13 * t * t  # 13/3 (q_-1 - q_0)^2: in S_1 of D- and S_2 of D+ (times k3)
    t = q0 - q1
    pp = k13 * t * t  # 13/3 (q_0 - q_1)^2: in S_2 of D- and S_1 of D+ (times k3)
    # D-: (a, b, c, d) = (q_-2, q_-1, q_0, q_1), middle candidate (5 D_-1 + 2 D_0 - D_-2) / 6;
    # D+: (q_2, q_1, q_0, q_-1), middle candidate (5 D_0 + 2 D_-1 - D_1) / 6
    minus = (np.float32(5.0) * dm1 + (_TWO * d0 - dm2)) - _jp_side(qm2, qm1, q0, q1, pm, pp, y3,
                                                                   k13, k3)
    plus = (np.float32(5.0) * d0 + (_TWO * dm1 - d1)) + _jp_side(q2, q1, q0, qm1, pp, pm, y3, k13,
                                                                 k3)
    return minus, plus


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def weno5_forward(fm2, fm1, f0, fp1, fp2, fp3, k13, k3):
    """WENO5 D+ times 6 dx alone, at the centre of 6 consecutive values f[i-2] .. f[i+3]: the
    upwind derivative of a position axis (``forward``); as in ``weno5_pair``."""
    dm2, dm1 = fm1 - fm2, f0 - fm1
    d0, d1, d2 = fp1 - f0, fp2 - fp1, fp3 - fp2
    qm1, q0, q1, q2 = dm1 - dm2, d0 - dm1, d1 - d0, d2 - d1
    t = q1 - q0
    p10 = k13 * t * t
    t = q0 - qm1
    p0m = k13 * t * t
    y3 = _THREE * (qm1 - _TWO * q0 + q1)
    return (np.float32(5.0) * d0 + (_TWO * dm1 - d1)) + _jp_side(q2, q1, q0, qm1, p10, p0m, y3,
                                                                 k13, k3)


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def weno5_factors(inv_dx):
    """(k13, k3) = 13 / 3, 1 / (4 dx^2): the smoothness indicators of raw differences
    (``weno5_pair``) in derivative units are k3 (k13 t^2 + r^2) + eps, the textbook
    13 / (12 dx^2) t^2 + 1 / (4 dx^2) r^2 + eps with k3 taken out, so that two of each side's
    three indicators are two multiply-adds with no addition after them (docs/solver.md,
    "Thirteenth release")."""
    return np.float32(13.0 / 3.0), np.float32(0.25) * (inv_dx * inv_dx)


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def weno_minus(fm3, fm2, fm1, f0, fp1, fp2, inv_dx):
    """The textbook WENO5 D- (``weno5_reference``) at the centre of 6 consecutive values
    f[i-3] .. f[i+2]: the reference kernels' form."""
    d1, d2, d3 = (fm2 - fm3) * inv_dx, (fm1 - fm2) * inv_dx, (f0 - fm1) * inv_dx
    d4, d5 = (fp1 - f0) * inv_dx, (fp2 - fp1) * inv_dx
    return weno5_reference(d1, d2, d3, d4, d5)


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def weno_plus(fm2, fm1, f0, fp1, fp2, fp3, inv_dx):
    """The textbook WENO5 D+ at the centre of 6 consecutive values f[i-2] .. f[i+3]."""
    d1, d2, d3 = (fp3 - fp2) * inv_dx, (fp2 - fp1) * inv_dx, (fp1 - f0) * inv_dx
    d4, d5 = (f0 - fm1) * inv_dx, (fm1 - fm2) * inv_dx
    return weno5_reference(d1, d2, d3, d4, d5)


# -- ghost layers -------------------------------------------------------------------------------

@njit(cache=True, inline="always")
def _extrapolate_end(f, end, inward, ghost):
    """The ``ghost`` nodes beyond one end of a grid line by linear extrapolation of its end node
    ``end`` (flat) and the next one inward (``inward``: the flat step towards the line's
    interior): f[-j] = (j + 1) f[0] - j f[1]. The arithmetic is float64 (int times float32),
    so the float32 result is the same with or without fused multiply-adds: every copy of this
    formula (here, inlined into the fast-math stage kernels, and ``_extrapolate_rows``) gives
    the same bits."""
    e0 = f[end]
    e1 = f[end + inward]
    for j in range(1, ghost + 1):
        f[end - j * inward] = (j + 1) * e0 - j * e1


@njit(cache=True, inline="always")
def _extrapolate_line(f, first, stride, m, ghost):
    """Fill the ``ghost`` nodes at both ends of one grid line (``_extrapolate_end``).
    ``first``: flat index of interior node 0; m: the interior count."""
    _extrapolate_end(f, first, stride, ghost)
    _extrapolate_end(f, first + (m - 1) * stride, -stride, ghost)


@njit(cache=True, inline="always")
def strides(shape, ghost):
    """Flat strides of axes 0, 1, 2 of a padded array (axis 3 has stride 1)."""
    st2 = shape[3] + 2 * ghost
    st1 = (shape[2] + 2 * ghost) * st2
    st0 = (shape[1] + 2 * ghost) * st1
    return st0, st1, st2


@njit(cache=True, parallel=True)
def fill_ghosts(flat, shape, ghost):
    """Linear extrapolation of the edge nodes into the ghost layers of every axis.

    ``shape`` is the interior (grid) shape. Only face ghosts are filled (the stencils are
    axis-aligned and never read edge or corner ghosts).
    """
    n0, n1, n2, n3 = shape[0], shape[1], shape[2], shape[3]
    st0, st1, st2 = strides(shape, ghost)
    for i0 in prange(n0):
        slab = (i0 + ghost) * st0
        for i1 in range(n1):
            for i2 in range(n2):
                _extrapolate_line(flat, slab + (i1 + ghost) * st1 + (i2 + ghost) * st2 + ghost, 1,
                                  n3, ghost)
        for i1 in range(n1):
            for i3 in range(n3):
                _extrapolate_line(flat, slab + (i1 + ghost) * st1 + ghost * st2 + i3 + ghost, st2,
                                  n2, ghost)
        for i2 in range(n2):
            for i3 in range(n3):
                _extrapolate_line(flat, slab + ghost * st1 + (i2 + ghost) * st2 + i3 + ghost, st1,
                                  n1, ghost)
    for i1 in prange(n1):
        for i2 in range(n2):
            for i3 in range(n3):
                _extrapolate_line(flat, ghost * st0 + (i1 + ghost) * st1 + (i2 + ghost) * st2
                                  + i3 + ghost, st0, n0, ghost)


@njit(cache=True, inline="always")
def _extrapolate_rows(f, p0, stride, lo, hi, ghost):
    """The ghost rows below interior row p0 (and p0 + stride) along one axis, nodes lo..hi-1
    (``_extrapolate_end``'s formula). The first three layers (all the solver has) in one loop
    that loads the two edge rows once: 20-35 % faster than a loop per layer (docs/solver.md,
    "Thirteenth release")."""
    u = np.uint64
    a, b = u(p0), u(p0 + stride)
    g1, g2, g3 = u(p0 - stride), u(p0 - 2 * stride), u(p0 - 3 * stride)
    for i3 in range(lo, hi):
        k = u(i3)
        e0 = f[a + k]
        e1 = f[b + k]
        f[g1 + k] = 2 * e0 - 1 * e1
        if ghost >= 2:
            f[g2 + k] = 3 * e0 - 2 * e1
        if ghost >= 3:
            f[g3 + k] = 4 * e0 - 3 * e1
    for j in range(4, ghost + 1):
        g = u(p0 - j * stride)
        for i3 in range(lo, hi):
            k = u(i3)
            f[g + k] = (j + 1) * f[a + k] - j * f[b + k]


def row_index(grid_shape) -> np.ndarray:
    """(i0, i1, i2) of every row, packed in one int64 (21 bits each), so kernels decode a row
    with shifts instead of integer divisions."""
    n0, n1, n2 = (int(n) for n in grid_shape[:3])
    i0, i1, i2 = np.meshgrid(np.arange(n0), np.arange(n1), np.arange(n2), indexing="ij")
    return (i0 | (i1 << 21) | (i2 << 42)).reshape(-1).astype(np.int64)


@njit(cache=True, inline="always")
def _unpack(p):
    m = (1 << 21) - 1
    return p & m, (p >> 21) & m, (p >> 42) & m


# -- activity: intervals per row ------------------------------------------------------------------
#
# Activity and change are kept per entry (goal, row) as one interval [lo, hi) of the last axis:
# the active nodes a stage computes, and the bounding interval of the nodes it changed (empty:
# lo = EMPTY_LO, hi = EMPTY_HI). Change intervals live in a padded 3-D layout per goal (``pad``
# rows of empty intervals on each side of axes 0-2), so the dilation reads its neighbours at
# plain offsets, without bounds checks.

EMPTY_LO = np.int32(1 << 30)
EMPTY_HI = np.int32(-(1 << 30))
MAX_PAD = 3  # the largest stencil radius (WENO5)


def change_intervals(grid_shape, pad: int = MAX_PAD) -> tuple[np.ndarray, np.ndarray]:
    """Empty change intervals (lo, hi) of both goals in the padded row layout (int32, flat)."""
    n = 2 * int(np.prod([int(x) + 2 * pad for x in grid_shape[:3]]))
    return np.full(n, EMPTY_LO, np.int32), np.full(n, EMPTY_HI, np.int32)


@njit(cache=True, inline="always")
def padded_row(ent, i0, i1, i2, n_rows, p0, p1, p2, pad):
    """Index of entry (goal, row (i0, i1, i2)) in the padded change layout."""
    g = 1 if ent >= n_rows else 0
    return ((g * p0 + i0 + pad) * p1 + i1 + pad) * p2 + i2 + pad


DILATE_BLOCK = 16  # int32 lanes of one 16-wide vector: what LLVM's loop in ``dilate`` takes


def dilate(clo, chi, xlo, xhi, alo, ahi, grid_shape, radius, pad, behind):
    """The active interval of every entry: the nodes whose stencil reads a changed node, OR the
    pointwise dependencies ``xlo``/``xhi`` (pass ``clo``/``chi`` for none).

    A node (row r, j) reads (r, j +- d) and the rows within ``radius`` of r along the speed
    axis 1; along the position axes 0 and 2, where only D+ is taken, the rows from ``behind``
    below r to ``radius`` above it (``BEHIND``). Its row's interval is the union of its
    own change interval grown by ``radius`` and those rows' change intervals (a bounding
    interval: a superset, hence exact). clo, chi, xlo, xhi: padded change layout; alo, ahi
    (out): per entry (goal-major). One kernel per (radius, behind) (``_dilation``)."""
    _dilation(int(radius), int(behind))(clo, chi, xlo, xhi, alo, ahi, grid_shape, pad)


@functools.cache
def _dilation(radius: int, behind: int):
    """``dilate``'s kernel for one stencil: with radius and behind compile-time constants, the
    loop over the neighbours unrolls inside the loop over a line's rows, which vectorises:
    each row's interval is one running min and max in registers, written once."""
    r = np.int32(radius)
    zero = np.int32(0)

    @njit(cache=True, parallel=True)
    def dilate_stencil(clo, chi, xlo, xhi, alo, ahi, grid_shape, pad):
        u = np.uint64
        n0, n1, n2, n3 = grid_shape[0], grid_shape[1], grid_shape[2], grid_shape[3]
        p1, p2 = n1 + 2 * pad, n2 + 2 * pad
        p0 = n0 + 2 * pad
        s0, s1 = u(p1 * p2), u(p2)
        n3_32 = np.int32(n3)
        # a line's rows rounded up to whole vectors (DILATE_BLOCK): the extra rows read the
        # padding and the next rows (in bounds), so the loop has no scalar remainder
        nb = (n2 + DILATE_BLOCK - 1) // DILATE_BLOCK * DILATE_BLOCK
        for line in prange(2 * n0):
            g = line // n0
            i0 = line - g * n0
            for i1 in range(n1):
                b = u(((g * p0 + i0 + pad) * p1 + i1 + pad) * p2 + pad)
                e = u(((g * n0 + i0) * n1 + i1) * n2)
                for i2 in range(nb):
                    k = b + u(i2)
                    lo = min(np.int32(clo[k] - r), xlo[k])
                    hi = max(np.int32(chi[k] + r), xhi[k])
                    for d in range(1, radius + 1):
                        ud = u(d)
                        lo = min(lo, clo[k + ud * s0], clo[k + ud * s1], clo[k - ud * s1],
                                 clo[k + ud])
                        hi = max(hi, chi[k + ud * s0], chi[k + ud * s1], chi[k - ud * s1],
                                 chi[k + ud])
                        if d <= behind:
                            lo = min(lo, clo[k - ud * s0], clo[k - ud])
                            hi = max(hi, chi[k - ud * s0], chi[k - ud])
                    if i2 < n2:  # masked stores: the rounding's rows are read, never written
                        alo[e + u(i2)] = max(lo, zero)
                        ahi[e + u(i2)] = min(hi, n3_32)

    return dilate_stencil


@njit(cache=True)
def schedule_entries(alo, ahi, entries, starts, n_chunks, entry_cost):
    """Compact the active entries (hi > lo) into ``entries`` and cut them into ``n_chunks``
    contiguous chunks of about equal work (active nodes + ``entry_cost`` per entry):
    ``starts[c]:starts[c + 1]`` is chunk c. Returns (active entries, active nodes)."""
    k = 0
    nodes = 0
    # branch-free compaction (activity is irregular, so branches would mispredict): every entry
    # is written at the next free slot, which only an active one claims
    for e in range(alo.size):
        w = ahi[e] - alo[e]
        entries[k] = e
        k += w > 0
        nodes += max(w, 0)
    work = nodes + k * entry_cost
    starts[0] = 0
    c = 1
    acc = 0
    for i in range(k):
        if c < n_chunks and acc * n_chunks >= c * work:
            starts[c] = i
            c += 1
        e = entries[i]
        acc += ahi[e] - alo[e] + entry_cost
    for j in range(c, n_chunks + 1):
        starts[j] = k
    return k, nodes


@njit(cache=True, parallel=True)
def fill_face_ghosts(out, alo, ahi, clo, chi, shape, ghost, pad, by_change):
    """Refill the axis-0, 1, 2 face ghosts that depend on rows written in this stage (``out``:
    a goal pair, flat, ``goal_pair``).

    The ghost rows beyond a face are a function of the line's two edge rows (the face row and
    the next one inward), node by node; each face row of each goal refills them over the nodes
    that may have changed: with ``by_change``, those of the two rows' change intervals (``clo``,
    ``chi``: this stage's, padded layout, empty for rows not computed; a node that kept its
    value keeps its ghosts right), otherwise those of their computed intervals (``alo``,
    ``ahi``; a forward Euler stage writes another array than the one it compares with). In
    parallel over the 12 faces (2 goals x 3 axes x 2 sides), with no activity list: the face
    rows are a fixed set.
    """
    n0, n1, n2 = shape[0], shape[1], shape[2]
    st0, st1, st2 = strides(shape, ghost)
    n_rows = n0 * n1 * n2
    p0, p1, p2 = n0 + 2 * pad, n1 + 2 * pad, n2 + 2 * pad
    goal_size = (n0 + 2 * ghost) * st0
    # the goals alternate in the task order, so that the static split of the 12 tasks gives each
    # thread three faces of each goal: goal 2's tube moves more, and its faces took 1.8 times
    # goal 1's, which a split by goal left one thread waiting for
    for task in prange(12):
        g = task % 2
        axis = task // 4
        high = (task // 2) % 2
        inward = -1 if high else 1
        if axis == 0:
            nb, nc, rs, ps, st = n1, n2, n1 * n2, p1 * p2, st0
        elif axis == 1:
            nb, nc, rs, ps, st = n0, n2, n2, p2, st1
        else:
            nb, nc, rs, ps, st = n0, n1, 1, 1, st2
        edge = (shape[axis] - 1) if high else 0
        for ib in range(nb):
            for ic in range(nc):
                if axis == 0:
                    i0, i1, i2 = edge, ib, ic
                elif axis == 1:
                    i0, i1, i2 = ib, edge, ic
                else:
                    i0, i1, i2 = ib, ic, edge
                ent = g * n_rows + (i0 * n1 + i1) * n2 + i2
                other = ent + inward * rs
                if by_change:
                    pr = padded_row(ent, i0, i1, i2, n_rows, p0, p1, p2, pad)
                    po = pr + inward * ps
                    lo, hi = min(clo[pr], clo[po]), max(chi[pr], chi[po])
                else:
                    lo, hi = EMPTY_LO, EMPTY_HI
                    if ahi[ent] > alo[ent]:
                        lo, hi = alo[ent], ahi[ent]
                    if ahi[other] > alo[other]:
                        lo, hi = min(lo, alo[other]), max(hi, ahi[other])
                if hi > lo:
                    row = (g * goal_size + (i0 + ghost) * st0 + (i1 + ghost) * st1
                           + (i2 + ghost) * st2 + ghost)
                    _extrapolate_rows(out, row, inward * st, lo, hi, ghost)


# -- the stage ----------------------------------------------------------------------------------

@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _h_weno(src, c, j, a1, a2, a3, b1, b2, b3, d1, d2, d3, e1, e2, e3, ix0, ix1, ix2, ix3, wk,
            coef, v1, ulp, ulm, uhp, uhm, uz, cn1, cp1, ref):
    """H at flat index c (node j along the last axis) of src with WENO5 derivatives: the
    fluxes on all four axes. The fast form (``weno5_pair``, ``weno5_forward``) works in raw
    differences and multiplies each axis's flux by 1 / dx once (the Godunov fluxes are
    positively homogeneous of degree one in (p-, p+)); ``v1`` is then v1 / (6 dx0) and ix1..ix3
    are 1 / (6 dx). ``wk``: the (k13, k3) factors of the four axes (``weno5_factors``), in one
    tuple. ``ref`` (a compile-time constant) evaluates the
    textbook forms (the Godunov flux ``dynamics.godunov_term``, ``weno5_reference``)."""
    f0 = src[c]
    if ref:
        h = v1 * weno_plus(src[c - a2], src[c - a1], f0, src[c + a1], src[c + a2], src[c + a3],
                           ix0)
        h += coef[C_V2, j] * weno_plus(src[c - d2], src[c - d1], f0, src[c + d1], src[c + d2],
                                       src[c + d3], ix2)
        dm1 = weno_minus(src[c - b3], src[c - b2], src[c - b1], f0, src[c + b1], src[c + b2],
                         ix1)
        dp1 = weno_plus(src[c - b2], src[c - b1], f0, src[c + b1], src[c + b2], src[c + b3],
                        ix1)
        dm3 = weno_minus(src[c - e3], src[c - e2], src[c - e1], f0, src[c + e1], src[c + e2],
                         ix3)
        dp3 = weno_plus(src[c - e2], src[c - e1], f0, src[c + e1], src[c + e2], src[c + e3],
                        ix3)
        h += godunov_term(dm1, dp1, cn1, cp1)
        h += godunov_term(dm3, dp3, coef[C_REF + 2, j], coef[C_REF + 3, j])
        return h
    h = v1 * weno5_forward(src[c - a2], src[c - a1], f0, src[c + a1], src[c + a2], src[c + a3],
                           wk[0], wk[1])
    h += (coef[C_V2, j] * ix2) * weno5_forward(src[c - d2], src[c - d1], f0, src[c + d1],
                                               src[c + d2], src[c + d3], wk[4], wk[5])
    dm1, dp1 = weno5_pair(src[c - b3], src[c - b2], src[c - b1], f0, src[c + b1], src[c + b2],
                          src[c + b3], wk[2], wk[3])
    dm3, dp3 = weno5_pair(src[c - e3], src[c - e2], src[c - e1], f0, src[c + e1], src[c + e2],
                          src[c + e3], wk[6], wk[7])
    # speed axes: exact Godunov flux of the piecewise-linear terms
    h += ix1 * upwind_min(dm1, dp1, ulp, ulm, uhp, uhm, uz)
    h += ix3 * upwind_max(dm3, dp3, coef[C_D, j], coef[C_D + 1, j], coef[C_D + 2, j],
                          coef[C_D + 3, j], coef[C_D + 4, j])
    return h


# Every order computes H in a loop of its own, over the active nodes rounded up to a multiple
# of this (the vector width), into a row buffer: no scalar remainder of its long loop body.
H_BLOCK = 8


@njit(cache=True, inline="always")
def _row_coefficients(coef, i1):
    """The coefficients of a row that depend on its v1 node i1 only: v1 (the s1 axis's speed),
    the control axis's upwind table (lo+, lo-, hi+, hi-, z) and its reference c_neg, c_pos."""
    return (coef[C_V1, i1], coef[C_U, i1], coef[C_U + 1, i1], coef[C_U + 2, i1],
            coef[C_U + 3, i1], coef[C_U + 4, i1], coef[C_REF, i1], coef[C_REF + 1, i1])


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _update(src, base, out, tw, kv, row, trow, lo, hi, n_h, hbuf, hrow, hoff, dt, w_base, w_src,
            tau, record, in_place, cmp_out):
    """The update of nodes lo..hi-1 of one row from their H in row ``hrow`` of ``hbuf`` (node lo
    at column ``hoff``): one Runge-Kutta stage, the obstacle, the time window (``record``) and
    the change interval; returns (first, last) index of the nodes that changed (EMPTY_LO,
    EMPTY_HI when none).

    The loop runs over the ``n_h`` nodes from lo the H loops computed (hi - lo rounded up to
    whole 8-wide vectors), so the scalar remainder LLVM may still emit never runs; the nodes
    past hi are read (in bounds, as in the H loops) but never written: their stores are
    conditional, which LLVM vectorises as masked stores (it never introduces a store the code
    does not make, so the next row's nodes, another thread's, are safe). Each node's
    arithmetic is unchanged."""
    u = np.uint64
    first = EMPTY_LO  # int32, so the loop vectorises 8 wide (int64 lanes would halve it)
    last = EMPTY_HI
    for i3 in range(lo, lo + n_h):
        keep = np.int32(i3) < np.int32(hi)
        c = u(row + i3)
        f0 = src[c]
        h = hbuf[hrow, hoff + u(i3 - lo)]
        old = out[c] if in_place else base[c]
        new = w_base * old + w_src * (f0 + dt * fmin(h, _ZERO))
        new = fmax(new, kv)
        if record:  # a conditional store: no load of the old window
            if keep & (old > _ZERO) & (new <= _ZERO):
                tw[u(trow + i3)] = tau + dt * old / (old - new)
        prev = out[c] if (cmp_out and not in_place) else old
        moved = keep & (new != prev)
        first = min(first, np.int32(i3) if moved else EMPTY_LO)
        last = max(last, np.int32(i3) if moved else EMPTY_HI)
        if keep:
            out[c] = new
    return first, last


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _h_eno(src, c, j, a1, a2, b1, b2, d1, d2, e1, e2, ix0, ix1, ix2, ix3, coef, v1, ulp, ulm,
           uhp, uhm, uz, cn1, cp1, eno, ref):
    """H at flat index c (node j along the last axis) of src with first-order or ENO2
    (``eno``) derivatives; ``ref`` evaluates the speed axes' Godunov flux in its general form."""
    f0 = src[c]
    # position axes: h = v * p with v >= 0, Godunov flux = v * D+ (upwind)
    h = v1 * forward(src[c - a1], f0, src[c + a1], src[c + a2], ix0, eno)
    h += coef[C_V2, j] * forward(src[c - d1], f0, src[c + d1], src[c + d2], ix2, eno)
    dm1, dp1 = one_sided(src[c - b2], src[c - b1], f0, src[c + b1], src[c + b2], ix1, eno)
    dm3, dp3 = one_sided(src[c - e2], src[c - e1], f0, src[c + e1], src[c + e2], ix3, eno)
    # speed axes: exact Godunov flux of the piecewise-linear terms
    if ref:
        h += godunov_term(dm1, dp1, cn1, cp1)
        h += godunov_term(dm3, dp3, coef[C_REF + 2, j], coef[C_REF + 3, j])
    else:
        h += upwind_min(dm1, dp1, ulp, ulm, uhp, uhm, uz)
        h += upwind_max(dm3, dp3, coef[C_D, j], coef[C_D + 1, j], coef[C_D + 2, j],
                        coef[C_D + 3, j], coef[C_D + 4, j])
    return h


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _row(src, base, out, tw, kv, row, trow, lo, hi, st0, st1, st2, ix0, ix1, ix2, ix3,
         coef, i1, dt, w_base, w_src, tau, record, in_place, cmp_out, order, ref, hbuf, hrow):
    """Update nodes lo..hi-1 of one row; returns (first, last) index of the nodes that changed
    (EMPTY_LO, EMPTY_HI when none). ``order`` (1 or 2), ``ref`` (reference Godunov flux),
    ``record``, ``in_place`` (out is base: read the old value from out, so the vectoriser sees
    one array, not two that overlap) and ``cmp_out`` are compile-time constants at each call site.

    As in the WENO5 kernels (``_chunk_weno``), H is computed first, in a loop of its own over
    whole blocks of H_BLOCK nodes from lo into this chunk's row buffer ``hbuf[hrow]`` (nodes
    past hi read ghosts and the next rows of src, in bounds; their H is discarded), then the
    update loop reads it: the long H loop then vectorises 8 wide and has no scalar remainder.
    Each node's arithmetic is unchanged.

    Indices are unsigned (uint64): Numba then emits no negative-index wraparound per load, which
    otherwise costs four integer instructions per stencil value.
    """
    u = np.uint64
    a1, a2 = u(st0), u(2 * st0)
    b1, b2 = u(st1), u(2 * st1)
    d1, d2 = u(st2), u(2 * st2)
    e1, e2 = u(1), u(2)
    v1, ulp, ulm, uhp, uhm, uz, cn1, cp1 = _row_coefficients(coef, i1)
    eno = order == 2
    n_h = (hi - lo + (H_BLOCK - 1)) // H_BLOCK * H_BLOCK
    for t in range(n_h):
        i3 = lo + t
        hbuf[hrow, u(t)] = _h_eno(src, u(row + i3), u(i3), a1, a2, b1, b2, d1, d2, e1, e2, ix0,
                                  ix1, ix2, ix3, coef, v1, ulp, ulm, uhp, uhm, uz, cn1, cp1, eno,
                                  ref)
    return _update(src, base, out, tw, kv, row, trow, lo, hi, n_h, hbuf, hrow, u(0), dt, w_base,
                   w_src, tau, record, in_place, cmp_out)


@njit(cache=True, inline="always")
def _entry_row(ent, rowidx, shape, ghost):
    """Entry ``ent``'s (i0, i1, i2) and the flat index of its row's first interior node in a
    goal pair (goal 2's padded array follows goal 1's)."""
    n_rows = shape[0] * shape[1] * shape[2]
    st0, st1, st2 = strides(shape, ghost)
    second = ent >= n_rows
    r = ent - n_rows if second else ent
    i0, i1, i2 = _unpack(rowidx[r])
    goal_base = (shape[0] + 2 * ghost) * st0 if second else 0
    row = goal_base + (i0 + ghost) * st0 + (i1 + ghost) * st1 + (i2 + ghost) * st2 + ghost
    return i0, i1, i2, row


@njit(cache=True, inline="always")
def _entry_done(out, clo, chi, ent, i0, i1, i2, row, lo, hi, first, last, shape, ghost, pad,
                by_change):
    """Record the entry's change interval; refill its row's ghosts along the last axis where
    they may have changed.

    Each end's ghosts are a function of the row's two end nodes there (``_extrapolate_end``),
    so an end is refilled only when one of its two nodes was written with a new value: changed
    (``first``, ``last``), or, unless ``by_change``, computed (lo .. hi - 1: a forward Euler
    stage writes another array than the one it compares with). The ghosts of an end whose nodes
    kept their values still hold their extrapolation."""
    n3 = shape[3]
    n_rows = shape[0] * shape[1] * shape[2]
    pr = padded_row(ent, i0, i1, i2, n_rows, shape[0] + 2 * pad, shape[1] + 2 * pad,
                    shape[2] + 2 * pad, pad)
    clo[pr] = first
    chi[pr] = last + 1 if last >= 0 else EMPTY_HI
    a, b = (first, last) if by_change else (lo, hi - 1)
    if a <= 1:
        _extrapolate_end(out, row, 1, ghost)
    if b >= n3 - 2:
        _extrapolate_end(out, row + n3 - 1, -1, ghost)


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _entry(src, base, out, tw, alo, ahi, clo, chi, ent, rowidx, k2, coef, inv_dx, shape, ghost,
           pad, dt, w_base, tau, record, in_place, cmp_out, order, ref, hbuf, hrow):
    """Compute the active interval of one entry (goal, row), record its change interval, and
    refill the row's own ghosts along the last axis (first order or ENO2: ``order`` 1, 2).
    src, base, out, tw: goal pairs, flat (``goal_pair``)."""
    i0, i1, i2, row = _entry_row(ent, rowidx, shape, ghost)
    kv = k2[i0 * shape[2] + i2]
    st0, st1, st2 = strides(shape, ghost)
    w_base = np.float32(w_base)
    first, last = _row(src, base, out, tw, kv, row, ent * shape[3], alo[ent], ahi[ent], st0,
                       st1, st2,
                       inv_dx[0], inv_dx[1], inv_dx[2], inv_dx[3], coef, i1, np.float32(dt),
                       w_base, _ONE - w_base, tau, record, in_place, cmp_out, order, ref, hbuf,
                       hrow)
    _entry_done(out, clo, chi, ent, i0, i1, i2, row, alo[ent], ahi[ent], first, last, shape,
                ghost, pad, cmp_out or in_place)


# -- software prefetch -----------------------------------------------------------------------
#
# Where a stage's arrays outgrow the caches (41^4 and up: a goal pair of 39 MB or more), each
# row waits on memory for the lines no row before it touched: its own rows of the output and of
# base, and the stencil's row on the leading plane along axis 0 (rows are visited with i0
# slowest, so the plane i0 + radius comes in first; the other stencil rows were read by earlier
# rows and are still cached). The stage kernels therefore prefetch these lines for the entry
# PREFETCH_AHEAD places ahead in their chunk (measured: docs/solver.md, "Tenth release"). A
# prefetch is only a hint: it never faults (the addresses of rows near the end may lie past an
# array) and changes no value.

PREFETCH_AHEAD = 2
_FLOATS_PER_LINE = 16  # float32 values in a 64-byte cache line


@intrinsic
def _prefetch(typingctx, arr, idx):
    """Hint the CPU to load the cache line of ``arr``'s element ``idx`` (flat; may be out of
    bounds) for reading, into every cache level (LLVM's ``llvm.prefetch``)."""
    sig = types.void(arr, idx)

    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        address = builder.bitcast(builder.gep(data, [args[1]]), ir.IntType(8).as_pointer())
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [address.type, i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0")
        # read (0), highest temporal locality (3), data cache (1)
        builder.call(fn, [address, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _atomic_load(typingctx, arr, idx):
    """Element ``idx`` of the int64 array ``arr``, read atomically (sequentially consistent)."""
    sig = types.int64(arr, idx)

    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        return builder.load_atomic(builder.gep(data, [args[1]]), "seq_cst", 8)

    return sig, codegen


@intrinsic
def _compare_exchange(typingctx, arr, idx, expected, desired):
    """Atomically replace ``arr[idx]`` (int64) by ``desired`` if it holds ``expected``; True
    when it did (LLVM's ``cmpxchg``, sequentially consistent)."""
    sig = types.boolean(arr, idx, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        pair = builder.cmpxchg(builder.gep(data, [args[1]]), args[2], args[3], "seq_cst",
                               "seq_cst")
        return builder.extract_value(pair, 1)

    return sig, codegen


@njit(cache=True, inline="always")
def _prefetch_entry(src, base, out, ent, alo, ahi, rowidx, shape, ghost, radius, with_base):
    """Prefetch the lines entry ``ent``'s stage will read first: its row of ``out`` (and of
    ``base`` when ``with_base``; in place, base is out) and its stencil's row of ``src`` on the
    leading axis-0 plane, over its active interval with the stencil and the H blocks'
    overrun."""
    row = _entry_row(ent, rowidx, shape, ghost)[3]
    lead = strides(shape, ghost)[0] * radius
    for k in range(row + alo[ent] - radius, row + ahi[ent] + radius + H_BLOCK, _FLOATS_PER_LINE):
        _prefetch(out, k)
        if with_base:
            _prefetch(base, k)
        _prefetch(src, k + lead)


# -- claiming work: each thread its own range, then the others' ends ---------------------------
#
# A stage's entries are cut into one range of about equal estimated work per thread
# (``schedule_entries``). With that split fixed, the thread done first waited for the other:
# in 31^4 marches the main thread spent 16-39 % more time in the WENO5 stage kernel than the
# other (the host, and short entries cost more per node than the estimate says; docs/solver.md,
# "Fourteenth release"). So the WENO5 kernels claim their work. Each range's unclaimed part is
# one int64 word, front in the low 32 bits and back in the high ones: its thread takes pieces
# of OWN_PIECE entries from the front; a thread whose own range is used up takes a quarter of
# what is left of another (at least STEAL_PIECE entries) from the back. Inside a piece both
# move forward, so a thread's rows stay contiguous in memory but for the few stolen pieces.
# Entries are independent (each writes its own row, ghosts and change interval), so which
# thread computes one changes no value. The first-order and ENO2 kernels keep the static
# split.

OWN_PIECE = 32
STEAL_PIECE = 16
_LOW32 = np.int64(0xFFFFFFFF)


def claim_words(starts: np.ndarray) -> np.ndarray:
    """The claim word of every range ``starts[c]:starts[c + 1]`` (front | back << 32)."""
    return starts[:-1] | (starts[1:] << 32)


@njit(cache=True, inline="always")
def _claim(claims, r, own):
    """Claim the next piece of range ``r``: from its front when ``own``, else from its back.
    Returns the piece as one int64, begin | end << 32 (empty when nothing is left): an int,
    not a tuple, since a tuple built at several return sites inside a parallel loop makes
    Numba's parfor lowering see a potential alias and drop ``noalias`` from every array
    argument, and the WENO5 tail loop then stays scalar."""
    while True:
        word = _atomic_load(claims, r)
        front = word & _LOW32
        back = word >> 32
        if front >= back:
            return np.int64(0)
        if own:
            mid = min(front + OWN_PIECE, back)
            if _compare_exchange(claims, r, word, mid | (back << 32)):
                return front | (mid << 32)
        else:
            mid = max(back - max(STEAL_PIECE, (back - front) // 4), front)
            if _compare_exchange(claims, r, word, front | (mid << 32)):
                return mid | (back << 32)


# -- WENO5 in batches of blocks ---------------------------------------------------------------
#
# A WENO5 node costs about 1.6 ns of arithmetic on one core, and a row's H loop, started per row,
# cost as much again in its set-up, its exit and the latency of its long body that no other row
# could overlap (docs/solver.md, "Eleventh release"). The WENO5 kernels therefore compute H for a
# *batch* of whole entries of a chunk at a time, in one loop over its *blocks* of WENO_BLOCK
# consecutive nodes of one row (one 16-wide vector) and one over its *tails* of TAIL_BLOCK nodes
# (an 8-wide one): an interval of n nodes is covered from its start by (n + 7) // 16 blocks and,
# when that leaves 1 to 8 nodes, one tail, so H is computed for n rounded up to a multiple of
# 8 (the nodes past the end read ghosts and the next rows, in bounds, and their H is
# discarded). The blocks and tails are listed first (``_list_blocks``), their H computed
# (``_h_blocks``), then each entry of the batch is updated from its H (``_update``). Each node's
# arithmetic is unchanged.

WENO_BLOCK = 16  # nodes per block: one 16-wide float32 vector
TAIL_BLOCK = 8  # nodes per tail: an 8-wide one
BATCH_COLUMNS = 512  # H values per batch at most (2 KiB), or one row's when a row has more
_SLOTS = 3  # int64 per listed block or tail: first node (flat), its i3 with i1 above bit 32,
# and its column in the H buffer


@njit(cache=True, inline="always")
def _cover(lo, hi):
    """The blocks and tail (0 or 1, an int) covering nodes lo .. hi - 1 from lo, and the H
    columns they take: the interval's length rounded up to whole tails. The tail count is an
    int, not a bool: with a bool LLVM left the tail loop scalar, at half the WENO5 speed, with
    the same values (docs/solver.md, "Twelfth release"; tests/test_vectorisation.py)."""
    k = (hi - lo + (WENO_BLOCK - TAIL_BLOCK - 1)) // WENO_BLOCK
    tail = 1 if hi - lo > k * WENO_BLOCK else 0
    return k, tail, k * WENO_BLOCK + tail * TAIL_BLOCK


def batch_columns(n3: int) -> int:
    """The H buffer columns of one batch: BATCH_COLUMNS, or enough for a whole row of n3
    nodes (rounded up to whole tails)."""
    return max(BATCH_COLUMNS, -(-int(n3) // TAIL_BLOCK) * TAIL_BLOCK)


def batch_slots(n3: int) -> int:
    """The int64 slots a batch's list needs (``Work.blocks``): its blocks from slot 0, its
    tails from the middle."""
    return 2 * _SLOTS * (batch_columns(n3) // TAIL_BLOCK)


@njit(cache=True, inline="always")
def _list_blocks(src, base, out, entries, i, end, alo, ahi, rowidx, shape, ghost, radius,
                 with_base, blocks, chunk, hcols):
    """List in ``blocks[chunk]`` the blocks (from slot 0) and tails (from the middle) of entries
    i, i + 1, .. of a chunk (ending at ``end``), as many whole entries as fit in ``hcols``
    columns of H (at least one: they hold a row's); returns the entry after the batch and the
    blocks and tails listed. Each listed entry's lines are prefetched (``_prefetch_entry``)
    for the loops that follow."""
    tails0 = blocks.shape[1] // 2
    nb = 0
    nt = 0
    col = 0
    j = i
    while j < end:
        ent = entries[j]
        lo = alo[ent]
        k, tail, cols = _cover(lo, ahi[ent])
        if col + cols > hcols:
            break
        _prefetch_entry(src, base, out, ent, alo, ahi, rowidx, shape, ghost, radius, with_base)
        _, i1, _, row = _entry_row(ent, rowidx, shape, ghost)
        for q in range(k + tail):
            j3 = lo + q * WENO_BLOCK
            s = _SLOTS * (nb + q) if q < k else tails0 + _SLOTS * nt
            blocks[chunk, s] = row + j3
            blocks[chunk, s + 1] = j3 | (i1 << 32)
            blocks[chunk, s + 2] = col + q * WENO_BLOCK
        nb += k
        nt += tail
        col += cols
        j += 1
    return j, nb, nt


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _h_blocks(src, coef, inv_dx, shape, ghost, blocks, chunk, first, n, width, hbuf, hrow, ref):
    """H of the ``n`` blocks of ``width`` nodes listed in ``blocks[chunk]`` from slot ``first``,
    each into its columns of ``hbuf[hrow]``: WENO5 (``_h_weno``; ``ref``: the textbook forms)."""
    u = np.uint64
    st0, st1, st2 = strides(shape, ghost)
    a1, a2, a3 = u(st0), u(2 * st0), u(3 * st0)
    b1, b2, b3 = u(st1), u(2 * st1), u(3 * st1)
    d1, d2, d3 = u(st2), u(2 * st2), u(3 * st2)
    e1, e2, e3 = u(1), u(2), u(3)
    ix0, ix1, ix2, ix3 = inv_dx[0], inv_dx[1], inv_dx[2], inv_dx[3]
    wk = weno5_factors(ix0) + weno5_factors(ix1) + weno5_factors(ix2) + weno5_factors(ix3)
    ix0_6 = ix0 * np.float32(1.0 / 6.0)
    if not ref:
        ix1 = ix1 * np.float32(1.0 / 6.0)  # the fast form's 6 dx D: 1 / (6 dx) goes with the
        ix2 = ix2 * np.float32(1.0 / 6.0)  # coefficients
        ix3 = ix3 * np.float32(1.0 / 6.0)
    for b in range(n):
        s = first + _SLOTS * b
        c0 = u(blocks[chunk, s])
        packed = blocks[chunk, s + 1]
        j0 = u(packed & 0xFFFFFFFF)
        col = u(blocks[chunk, s + 2])
        v1, ulp, ulm, uhp, uhm, uz, cn1, cp1 = _row_coefficients(coef, packed >> 32)
        if not ref:
            v1 = v1 * ix0_6
        for t in range(width):
            hbuf[hrow, col + u(t)] = _h_weno(src, c0 + u(t), j0 + u(t), a1, a2, a3, b1, b2, b3,
                                             d1, d2, d3, e1, e2, e3, ix0, ix1, ix2, ix3, wk,
                                             coef, v1, ulp, ulm, uhp, uhm, uz, cn1, cp1, ref)


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _chunk_weno(src, base, out, tw, alo, ahi, clo, chi, entries, begin, end, rowidx, k2, coef,
                inv_dx, shape, ghost, pad, dt, w_base, tau, record, in_place, cmp_out, ref, hbuf,
                blocks, chunk, radius):
    """Entries ``entries[begin:end]`` (a piece claimed by the thread of range ``chunk``, whose
    row of ``hbuf`` and ``blocks`` it uses) of a WENO5 stage, batch by batch: list the blocks
    and tails, compute their H, update each entry and record its change interval."""
    hrow = np.uint64(chunk)
    n3 = shape[3]
    tails0 = blocks.shape[1] // 2
    hcols = tails0 // _SLOTS * TAIL_BLOCK  # the columns whose tails the list can hold
    w_base = np.float32(w_base)
    w_src = _ONE - w_base
    dt = np.float32(dt)
    i = begin
    while i < end:
        j, nb, nt = _list_blocks(src, base, out, entries, i, end, alo, ahi, rowidx, shape, ghost,
                                 radius, not in_place, blocks, chunk, hcols)
        _h_blocks(src, coef, inv_dx, shape, ghost, blocks, chunk, 0, nb, WENO_BLOCK, hbuf, hrow,
                  ref)
        _h_blocks(src, coef, inv_dx, shape, ghost, blocks, chunk, tails0, nt, TAIL_BLOCK, hbuf,
                  hrow, ref)
        col = np.uint64(0)
        for e in range(i, j):
            ent = entries[e]
            i0, i1, i2, row = _entry_row(ent, rowidx, shape, ghost)
            lo, hi = alo[ent], ahi[ent]
            n_h = _cover(lo, hi)[2]
            first, last = _update(src, base, out, tw, k2[i0 * shape[2] + i2], row, ent * n3, lo,
                                  hi, n_h, hbuf, hrow, col, dt, w_base, w_src, tau, record,
                                  in_place, cmp_out)
            _entry_done(out, clo, chi, ent, i0, i1, i2, row, lo, hi, first, last, shape, ghost,
                        pad, cmp_out or in_place)
            col += np.uint64(n_h)
        i = j


# One kernel per (order, mode) of the fast flux, each compiled on its first call. The mode's flags
# are closure constants, so branches fold away and the loops vectorise: INTERMEDIATE (out: a
# scratch array, changes against its old content), FINAL_IN_PLACE (out is base), FINAL (out
# another array: forward Euler). The final stages record time windows and compare against base.
# The parallel loop runs over chunks of entries of about equal work (``schedule_entries``).
# Numba's cache keys a closure by its constants too, so each kernel has its own cache entry.
INTERMEDIATE, FINAL_IN_PLACE, FINAL = 0, 1, 2  # stage modes

GHOSTS = {1: 2, 2: 2, 5: 3}  # ghost layers per side each derivative order needs
RADIUS = {1: 1, 2: 2, 5: 3}  # stencil radius of one stage along each axis
_WENO_RADIUS = RADIUS[5]  # what the reference WENO5 kernel prefetches (a constant for Numba)

# The modes each spatial order's time integrator runs (``march.SCHEMES`` pairs them): forward
# Euler with first order is one FINAL stage; TVD-RK2 with ENO2 and TVD-RK3 with WENO5 write
# their intermediate stages to scratch and the last one in place. Only these kernels exist: a
# cold start compiles the one or two a scheme uses, and no untested combination can be called.
STAGE_MODES = {1: (FINAL,), 2: (INTERMEDIATE, FINAL_IN_PLACE),
               5: (INTERMEDIATE, FINAL_IN_PLACE)}


def _fast_stage(order: int, mode: int):
    """The stage kernel of spatial ``order`` (1, 2: ``_entry``; 5: ``_chunk_weno``) in ``mode``."""
    record = mode != INTERMEDIATE
    in_place = mode == FINAL_IN_PLACE
    cmp_out = mode == INTERMEDIATE
    radius = RADIUS[order]  # of the prefetched stencil
    if order == 5:
        @njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
        def stage_weno(src, base, out, tw, alo, ahi, clo, chi, entries, starts, rowidx, k2, coef,
                       inv_dx, shape, ghost, pad, dt, w_base, tau, hbuf, blocks, claims):
            n = starts.size - 1
            for c in prange(n):
                for k in range(n):  # its own range first, then the others' (``_claim``)
                    r = c + k if c + k < n else c + k - n
                    while True:
                        piece = _claim(claims, r, k == 0)
                        i = piece & _LOW32
                        j = piece >> 32
                        if i >= j:
                            break
                        _chunk_weno(src, base, out, tw, alo, ahi, clo, chi, entries, i, j,
                                    rowidx, k2, coef, inv_dx, shape, ghost, pad, dt, w_base, tau,
                                    record, in_place, cmp_out, False, hbuf, blocks, c, radius)
        return stage_weno

    @njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
    def stage(src, base, out, tw, alo, ahi, clo, chi, entries, starts, rowidx, k2, coef, inv_dx,
              shape, ghost, pad, dt, w_base, tau, hbuf, blocks):
        for c in prange(starts.size - 1):
            hrow = np.uint64(c)
            for i in range(starts[c], starts[c + 1]):
                if i + PREFETCH_AHEAD < starts[c + 1]:
                    _prefetch_entry(src, base, out, entries[i + PREFETCH_AHEAD], alo, ahi,
                                    rowidx, shape, ghost, radius, not in_place)
                _entry(src, base, out, tw, alo, ahi, clo, chi, entries[i], rowidx, k2, coef,
                       inv_dx, shape, ghost, pad, dt, w_base, tau, record, in_place, cmp_out,
                       order, False, hbuf, hrow)
    return stage


FAST_STAGES = {(order, mode): _fast_stage(order, mode)
               for order, modes in STAGE_MODES.items() for mode in modes}


# Reference-flux kernels (tests and benchmarks only): one per order, the flags stay runtime
# values (``mode``).
@njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def _stage_o1_ref(src, base, out, tw, alo, ahi, clo, chi, entries, starts, rowidx, k2, coef,
                  inv_dx, shape, ghost, pad, dt, w_base, tau, mode, hbuf, blocks):
    for c in prange(starts.size - 1):
        hrow = np.uint64(c)
        for i in range(starts[c], starts[c + 1]):
            _entry(src, base, out, tw, alo, ahi, clo, chi, entries[i], rowidx, k2,
                   coef, inv_dx, shape, ghost, pad, dt, w_base, tau, mode != 0, mode == 1,
                   mode == 0, 1, True, hbuf, hrow)


@njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def _stage_o2_ref(src, base, out, tw, alo, ahi, clo, chi, entries, starts, rowidx, k2, coef,
                  inv_dx, shape, ghost, pad, dt, w_base, tau, mode, hbuf, blocks):
    for c in prange(starts.size - 1):
        hrow = np.uint64(c)
        for i in range(starts[c], starts[c + 1]):
            _entry(src, base, out, tw, alo, ahi, clo, chi, entries[i], rowidx, k2,
                   coef, inv_dx, shape, ghost, pad, dt, w_base, tau, mode != 0, mode == 1,
                   mode == 0, 2, True, hbuf, hrow)


@njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def _stage_o5_ref(src, base, out, tw, alo, ahi, clo, chi, entries, starts, rowidx, k2, coef,
                  inv_dx, shape, ghost, pad, dt, w_base, tau, mode, hbuf, blocks):
    for c in prange(starts.size - 1):
        _chunk_weno(src, base, out, tw, alo, ahi, clo, chi, entries, starts[c], starts[c + 1],
                    rowidx, k2, coef, inv_dx, shape, ghost, pad, dt, w_base, tau, mode != 0,
                    mode == 1, mode == 0, True, hbuf, blocks, c, _WENO_RADIUS)


REF_STAGES = {1: _stage_o1_ref, 2: _stage_o2_ref, 5: _stage_o5_ref}
# How far below a node its position-axis stencil reaches: D+ alone reads f[i-2..i+3] (WENO5),
# f[i-1..i+2] (ENO2). First order reads f[i..i+1], but the top ghost it reads there is
# extrapolated from the rows n-1 and n-2, so it keeps one row (the full radius).
BEHIND = {1: 1, 2: 1, 5: 2}
ENTRY_COST = 16  # per-entry overhead in node-equivalents, for balancing the chunks


class Work:
    """The entries a stage computes: their active intervals and the compacted list cut into
    chunks of about equal work (``schedule``)."""

    def __init__(self, grid_shape, n_chunks: int):
        n_rows = int(np.prod(grid_shape[:3]))
        self.grid_shape = np.asarray(grid_shape, dtype=np.int64)
        self.alo = np.zeros(2 * n_rows, np.int32)
        self.ahi = np.zeros(2 * n_rows, np.int32)
        self.entries = np.zeros(2 * n_rows, np.int64)
        self.starts = np.zeros(n_chunks + 1, np.int64)
        # one H row buffer per chunk (the stage kernels' hbuf): an argument, not an allocation
        # inside the parallel loop, so LLVM knows it overlaps none of the stencil's arrays
        # (WENO5: a batch's blocks and tails, listed in ``blocks``, _SLOTS int64 each)
        n3 = int(grid_shape[3])
        self.blocks = np.zeros((n_chunks, batch_slots(n3)), np.int64)
        self.hbuf = np.zeros((n_chunks, max(n3 + H_BLOCK, batch_columns(n3))), np.float32)
        self.claims = np.zeros(n_chunks, np.int64)  # the WENO5 kernels' claim words (_claim)
        self.n_entries = 0

    def set_full(self):
        """Every node of every entry."""
        self.alo[:] = 0
        self.ahi[:] = self.grid_shape[3]
        return self.schedule()

    def schedule(self) -> int:
        """Compact and chunk the entries with a non-empty interval; returns the active nodes."""
        self.n_entries, nodes = schedule_entries(self.alo, self.ahi, self.entries, self.starts,
                                                 self.starts.size - 1, ENTRY_COST)
        return int(nodes)


def hji_stage(src, base, out, tw, work, clo, chi, rowidx, k2, coef, inv_dx, shape, ghost, dt,
              w_base, tau, mode, order, ref=False, pad=MAX_PAD, check=True):
    """One fused stage of TVD Runge-Kutta for V_tau = min(0, H), V >= k, both goals.

    src, base, out, tw: goal pairs (``goal_pair``: goal 1 in row 0, goal 2 in row 1; padded,
    tw unpadded); src must have its ghosts filled, and the stage refills out's ghosts where they
    depend on computed rows. ``mode``: INTERMEDIATE (out is a scratch pair, never src or base;
    changes compare with its previous content), FINAL_IN_PLACE (out is base) or FINAL (out is
    another pair): the final modes record time windows and compare with base; only the modes
    ``order``'s scheme runs (``STAGE_MODES``) have a kernel, others raise. work: a scheduled
    ``Work`` (the active intervals); clo, chi (out): the change intervals of the computed
    entries, in the padded layout of ``change_intervals`` (entries not computed are left as they
    are). rowidx: ``row_index``. k2: the conflict function on (s1, s2), flat (n0 * n2). coef:
    the (N_COEF, n_max) table (march.Solver builds it).

    The kernels take each pair as one flat array and never select between arrays, so Numba
    finds no aliases among their arguments and marks them ``noalias``: LLVM then vectorises the
    stage's loops without run-time overlap checks. The promise is checked here: no array the
    stage writes (out, tw, clo, chi, the row buffers) shares memory with another argument, and
    in place the kernel reads the old value from out and never touches base (it gets a
    one-element stand-in). ``check=False`` skips these checks (about 50 us of Python per call):
    for a caller that passes arrays it has checked before (the march checks each stage's
    arrays in its first step; they are the same arrays in every step).

    The WENO5 kernels balance the threads by claiming pieces of ``work``'s ranges at run time
    (``_claim``); ``work.claims`` is reset here before each call.
    """
    if int(mode) not in STAGE_MODES.get(order, ()):
        raise ValueError(f"no stage kernel for order {order} in mode {mode}: the schemes run "
                         f"{STAGE_MODES} (order: modes)")
    if mode == FINAL_IN_PLACE:
        if out is not base:
            raise ValueError("FINAL_IN_PLACE needs out to be base")
        base = _UNUSED_BASE
    if check:
        _check_stage_arrays(src, base, out, tw, work, clo, chi, rowidx, k2, coef, inv_dx, shape)
    if work.n_entries == 0:
        return
    out_flat = out.reshape(-1)
    args = (src.reshape(-1), base.reshape(-1), out_flat, tw.reshape(-1), work.alo, work.ahi,
            clo, chi, work.entries[:work.n_entries], work.starts, rowidx, k2, coef, inv_dx, shape,
            ghost, pad, np.float32(dt), np.float32(w_base), np.float32(tau))
    if ref:
        REF_STAGES[order](*args, int(mode), work.hbuf, work.blocks)
    else:
        kernel = FAST_STAGES[(order, int(mode))]
        if order == 5:
            work.claims[:] = claim_words(work.starts)
            kernel(*args, work.hbuf, work.blocks, work.claims)
        else:
            kernel(*args, work.hbuf, work.blocks)
    fill_face_ghosts(out_flat, work.alo, work.ahi, clo, chi, shape, ghost, pad, mode != FINAL)


def _check_stage_arrays(src, base, out, tw, work, clo, chi, rowidx, k2, coef, inv_dx, shape):
    """``hji_stage``'s promise to the kernels: goal pairs, and no written array sharing memory
    with another argument (base: the in-place stand-in already)."""
    pairs = (src, base, out, tw)
    if any(not (isinstance(p, np.ndarray) and p.ndim == 2 and p.shape[0] == 2
                and p.flags.c_contiguous and p.dtype == np.float32) for p in pairs):
        raise ValueError("src, base, out and tw must be C-contiguous float32 goal pairs")
    written = {"out": out, "tw": tw, "clo": clo, "chi": chi, "work.hbuf": work.hbuf,
               "work.blocks": work.blocks, "work.claims": work.claims}
    others = {"src": src, "base": base, "work.alo": work.alo, "work.ahi": work.ahi,
              "work.entries": work.entries, "work.starts": work.starts, "rowidx": rowidx,
              "k2": k2, "coef": coef, "inv_dx": inv_dx, "shape": shape, **written}
    for name, w in written.items():
        for other, x in others.items():
            if other != name and np.may_share_memory(w, x):
                raise ValueError(f"{name} must not share memory with {other}")


# What the in-place stage gets for base, which it never reads (hji_stage).
_UNUSED_BASE = np.zeros((2, 1), np.float32)


def goal_pair(size: int) -> np.ndarray:
    """A zeroed (2, size) float32 array: one flat (padded) array per goal, goal 2's after goal
    1's in memory, as the stage kernels take them."""
    return np.zeros((2, int(size)), dtype=np.float32)
