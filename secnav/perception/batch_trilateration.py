"""Trilateration of many fixes at once: :func:`secnav.perception.trilateration.trilaterate` over a batch axis.

The kinematic world (:mod:`secnav.kinematic`) localises a thousand trials per capture tick; calling the scalar solver
(L-BFGS-B through SciPy, ~0.7 ms a call) a thousand times per tick would cost more than everything else together.
:func:`trilaterate_batch` solves the same problem for ``B`` fixes of up to ``n`` landmarks each in one numpy
program, and gives the same answers as the scalar solver on the same inputs (``tests/test_kinematic.py`` compares
them):

- the same checks in the same order, with the same thresholds: fewer than ``min_landmarks`` landmarks
  (``"too_few"``), the spread ratio of the landmark layout (``"collinear"``; relaxed to
  :data:`~secnav.perception.trilateration.HINTED_COLLINEARITY_TOL` with a hint), the weighted linear system's
  rank and condition number (``"ill_conditioned"``), the RMS residual gate (``"inconsistent"``) and the covariance's
  determinant (``"ill_conditioned"``);
- the same start (the hint, or the weighted linear least-squares solution, clipped into the bounds) and the same
  cost, ``χ²(p) = Σ ((‖p − l_i‖ − r_i)/σ_i)²``, minimised by **Newton** (Gauss–Newton where the Hessian is not
  positive definite) with a step-halving line search
  instead of L-BFGS-B. Both converge to the minimum nearest the start; Gauss–Newton is the natural solver of a
  small nonlinear least-squares problem and needs no per-fix optimiser object. Projected onto the bounds after
  each step (the map bounds; a fix on them is rare, and there the two solvers may differ by the projection);
- the same covariance ``(Jᵀ W J)⁻¹`` at the solution, RMS residual and χ².

Each fix's landmarks are the rows of ``positions`` where ``valid`` is True, each landmark once (the scalar
solver's de-duplication, :func:`~secnav.perception.trilateration.one_per_landmark`, is the caller's job here).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from secnav.description.reductions import clip, col_sum, hypot_exceeds, row_sum
from secnav.perception.trilateration import DEFAULT_COLLINEARITY_TOL, HINTED_COLLINEARITY_TOL, Bounds

__all__ = ["CODES", "BatchFix", "trilaterate_batch"]

CODES = ("", "too_few", "collinear", "ill_conditioned", "inconsistent", "no_solution")
"""``BatchFix.code`` indexes this: 0 is a fix, the others are :class:`~secnav.perception.trilateration.NoFix` codes."""
OK, TOO_FEW, COLLINEAR, ILL_CONDITIONED, INCONSISTENT, NO_SOLUTION = range(6)

_MAX_CONDITION = 1e10  # as the scalar solver
_ITERATIONS = 30  # Gauss-Newton converges in 3-6 steps from the layout fit's start; the rest cost almost nothing
_STEPS = (1.0, 0.5, 0.25, 0.125, 0.0625)  # the line search's step fractions, largest first
_STEP_TOL_M = 1e-8  # a step this short has converged (the scalar solver stops at ~1e-5 of the range sigma, ~1e-6 m)


@dataclass(frozen=True)
class BatchFix:
    """``B`` fixes: ``ok`` (B,), ``xy`` (B, 2), ``covariance`` (B, 2, 2), ``residual_rms_m``, ``chi2`` (B,), ``code``
    (B,) into :data:`CODES`. Where ``ok`` is False the numbers are NaN."""

    ok: np.ndarray
    xy: np.ndarray
    covariance: np.ndarray
    residual_rms_m: np.ndarray
    chi2: np.ndarray
    code: np.ndarray


def _count(valid: np.ndarray) -> np.ndarray:
    """``valid.sum(axis=1)`` of a (B, n) bool array (an integer: any order is exact)."""
    out = valid[:, 0].astype(np.int64)
    for j in range(1, valid.shape[1]):
        out += valid[:, j]
    return out


def _spread_ratio(px: np.ndarray, py: np.ndarray, valid: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Smallest over largest singular value of the centred positions of each fix's landmarks."""
    n = np.maximum(count, 1)
    mx, my = col_sum(px * valid) / n, col_sum(py * valid) / n
    rx, ry = (px - mx[:, None]) * valid, (py - my[:, None]) * valid
    sxx, syy, sxy = col_sum(rx * rx), col_sum(ry * ry), col_sum(rx * ry)
    half_tr, root = 0.5 * (sxx + syy), np.sqrt(0.25 * (sxx - syy) ** 2 + sxy * sxy)
    low, high = half_tr - root, half_tr + root
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(high > 0, np.sqrt(np.maximum(low, 0.0) / np.where(high > 0, high, 1.0)), 0.0)


def _linear(
    px: np.ndarray, py: np.ndarray, ranges: np.ndarray, sigmas: np.ndarray, valid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The weighted linear least-squares positions (B, 2) and whether each system is well conditioned."""
    sq_sd = np.where(valid, sigmas * np.sqrt(4.0 * ranges * ranges + 2.0 * sigmas * sigmas), np.inf)
    smallest = sq_sd[:, 0]
    for j in range(1, sq_sd.shape[1]):  # the row minimum (exact in any order: no NaN or zero here)
        smallest = np.minimum(smallest, sq_sd[:, j])
    smallest = smallest[:, None]
    row_w = np.where(valid, np.where(np.isfinite(smallest), smallest, 1.0) / sq_sd, 0.0)
    omega = row_w * row_w / np.maximum(row_sum(row_w * row_w)[:, None], 1e-300)
    cx, cy = col_sum(omega * px), col_sum(omega * py)
    rx, ry = (px - cx[:, None]) * valid, (py - cy[:, None]) * valid
    k = (rx * rx + ry * ry) - np.where(valid, ranges * ranges, 0.0)
    ax, ay = 2.0 * rx * row_w, 2.0 * ry * row_w
    b = (k - np.einsum("bn,bn->b", omega, k)[:, None]) * row_w
    a00, a01, a10, a11 = col_sum(ax * ax), col_sum(ax * ay), col_sum(ay * ax), col_sum(ay * ay)
    b0, b1 = col_sum(ax * b), col_sum(ay * b)
    half_tr = 0.5 * (a00 + a11)
    root = np.sqrt(0.25 * (a00 - a11) ** 2 + a01**2)
    low, high = half_tr - root, half_tr + root  # squared singular values of A
    well = (low > 0) & (np.sqrt(np.maximum(high, 0.0)) <= _MAX_CONDITION * np.sqrt(np.maximum(low, 0.0)))
    det = a00 * a11 - a01 * a10
    well &= det != 0
    safe = np.where(well, det, 1.0)
    qx, qy = (a11 * b0 - a01 * b1) / safe, (a00 * b1 - a10 * b0) / safe
    return np.stack([cx + qx, cy + qy], axis=1), well & np.isfinite(qx) & np.isfinite(qy)


def _residuals(
    qx: np.ndarray, qy: np.ndarray, px: np.ndarray, py: np.ndarray, r: np.ndarray, w: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """At the points (qx, qy) (b,): offsets to the landmarks, distances, weighted residuals and the cost."""
    dx, dy = qx[:, None] - px, qy[:, None] - py
    d = np.sqrt(dx * dx + dy * dy)
    e = (d - r) * w
    return dx, dy, d, e, np.einsum("bn,bn->b", e, e)


def _gauss_newton(
    q: np.ndarray, pos: np.ndarray, ranges: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """Minimise χ² from q (B, 2): Newton (or Gauss-Newton) steps, each the largest of :data:`_STEPS` that lowers the
    cost.

    A fix stops when no step fraction lowers its cost or its step is below ``_STEP_TOL_M``; the iterations work on
    the fixes still moving only (their landmarks, ranges and weights are compacted with them), and each evaluates
    the distances once (at the new point, where the next step's Jacobian is taken). The shorter step fractions of
    the fixes whose full step does not lower the cost are evaluated together, and each such fix takes the largest
    that does: what trying them one after the other would give.
    """
    qx, qy = q[:, 0].copy(), q[:, 1].copy()
    px, py, r = pos[..., 0], pos[..., 1], ranges
    live = np.arange(len(q))
    dx, dy, d, e, cost = _residuals(qx, qy, px, py, r, w)
    halves = np.asarray(_STEPS[1:])[:, None]  # (F, 1)
    for _ in range(_ITERATIONS):
        if not len(live):
            break
        if d.min() > 0:  # the usual case: no distance is 0, so the guarded divisions below are plain ones
            inv = w / d
            curv = e * w / d
            ux, uy = dx / d, dy / d
        else:
            inv = np.divide(w, d, out=np.zeros_like(d), where=d > 0)
            curv = np.divide(e * w, d, out=np.zeros_like(d), where=d > 0)
            ux = np.divide(dx, d, out=np.zeros_like(d), where=d > 0)
            uy = np.divide(dy, d, out=np.zeros_like(d), where=d > 0)
        jx, jy = dx * inv, dy * inv
        a, b, c = np.einsum("bn,bn->b", jx, jx), np.einsum("bn,bn->b", jx, jy), np.einsum("bn,bn->b", jy, jy)
        gx, gy = np.einsum("bn,bn->b", jx, e), np.einsum("bn,bn->b", jy, e)
        # Newton's Hessian adds the residuals' curvature, Σ e_i w_i (I − u uᵀ)/d_i: where it is positive definite
        # its step converges quadratically also when the residuals are large (Gauss-Newton's alone crawls along a
        # flat valley then); elsewhere the Gauss-Newton matrix, always positive semi-definite.
        ha = a + np.einsum("bn,bn->b", curv, 1.0 - ux * ux)
        hb = b - np.einsum("bn,bn->b", curv, ux * uy)
        hc = c + np.einsum("bn,bn->b", curv, 1.0 - uy * uy)
        newton = (ha > 0) & (ha * hc - hb * hb > 1e-12 * (ha + hc) ** 2)
        if newton.all():  # the usual case near the solution
            a, b, c = ha, hb, hc
        else:
            a, b, c = np.where(newton, ha, a), np.where(newton, hb, b), np.where(newton, hc, c)
        det = a * c - b * b
        good = det > 1e-300
        if good.all():
            sx, sy = -(c * gx - b * gy) / det, -(a * gy - b * gx) / det
        else:
            det = np.where(good, det, 1.0)
            sx = np.where(good, -(c * gx - b * gy) / det, 0.0)
            sy = np.where(good, -(a * gy - b * gx) / det, 0.0)
        x0, y0 = qx[live], qy[live]
        nx, ny = clip(x0 + sx, lo[0], hi[0]), clip(y0 + sy, lo[1], hi[1])
        ndx, ndy, nd, ne, ncost = _residuals(nx, ny, px, py, r, w)
        worse = ~(ncost < cost)
        idx = np.nonzero(worse)[0]
        if len(idx):  # the full step almost always lowers the cost; the shorter ones are for the rest
            m, f, n = len(idx), len(halves), px.shape[1]
            hx = clip(x0[idx] + halves * sx[idx], lo[0], hi[0])  # (F, m): fraction-major
            hy = clip(y0[idx] + halves * sy[idx], lo[1], hi[1])
            # _residuals of the F·m points, each row's landmarks broadcast over the fractions. (Rows of 2-D
            # arrays are gathered with take: the same copy as indexing, without its per-row cost.)
            hdx = (hx[:, :, None] - px.take(idx, axis=0)).reshape(-1, n)
            hdy = (hy[:, :, None] - py.take(idx, axis=0)).reshape(-1, n)
            hd = np.sqrt(hdx * hdx + hdy * hdy)
            he = ((hd.reshape(f, m, n) - r.take(idx, axis=0)) * w.take(idx, axis=0)).reshape(-1, n)
            hcost = np.einsum("bn,bn->b", he, he)
            hx, hy = hx.reshape(-1), hy.reshape(-1)
            lower = hcost.reshape(f, m) < cost[idx]
            found = lower.any(axis=0)
            pick = np.argmax(lower, axis=0)[found] * m + np.nonzero(found)[0]  # the largest fraction that lowers
            k = idx[found]
            nx[k], ny[k], ncost[k] = hx[pick], hy[pick], hcost[pick]
            # The picked rows of the (F·m, n) arrays into rows k of the (b, n) ones (all fresh, contiguous),
            # through flat indices: the same elements as ndx[k] = hdx[pick], without indexing's per-row cost.
            cols = np.arange(n)
            dst, src = (k[:, None] * n + cols).reshape(-1), (pick[:, None] * n + cols).reshape(-1)
            for to, of in ((ndx, hdx), (ndy, hdy), (nd, hd), (ne, he)):
                to.reshape(-1)[dst] = of.reshape(-1).take(src)
            worse[k] = False
        moved = ~worse
        qx[live[moved]], qy[live[moved]] = nx[moved], ny[moved]
        keep = moved & hypot_exceeds(sx, sy, _STEP_TOL_M)
        if not keep.all():  # compress: the rows indexing would copy, without its per-row cost
            live = live[keep]
            px, py, r, w = (a.compress(keep, axis=0) for a in (px, py, r, w))
            dx, dy, d, e = (a.compress(keep, axis=0) for a in (ndx, ndy, nd, ne))
            cost = ncost[keep]
        else:
            dx, dy, d, e, cost = ndx, ndy, nd, ne, ncost
    return np.stack([qx, qy], axis=1)


def trilaterate_batch(
    positions: np.ndarray,
    ranges: np.ndarray,
    sigmas: np.ndarray,
    valid: np.ndarray,
    bounds: Bounds | None,
    *,
    min_landmarks: int = 3,
    collinearity_tol: float = DEFAULT_COLLINEARITY_TOL,
    max_residual_m: float | None = None,
    hint: np.ndarray | None = None,
) -> BatchFix:
    """``B`` fixes at once; the arguments are :func:`~secnav.perception.trilateration.trilaterate`'s, per row.

    ``positions`` (B, n, 2) or (n, 2) (the same landmarks for every fix), ``ranges``, ``sigmas`` and ``valid``
    (B, n): a fix uses the landmarks where ``valid``; ``hint`` (B, 2) or None.
    """
    ranges = np.asarray(ranges, dtype=float)
    B, n = ranges.shape
    pos = np.broadcast_to(np.asarray(positions, dtype=float), (B, n, 2))
    if not n:  # no landmark at all: one unusable column (the column sums below need one) gives the same answer
        pos, ranges, sigmas, valid, n = np.zeros((B, 1, 2)), np.full((B, 1), np.nan), np.ones((B, 1)), False, 1
    px, py = pos[..., 0], pos[..., 1]
    valid = np.asarray(valid, dtype=bool) & np.isfinite(ranges) & (np.asarray(sigmas) > 0)
    sig = np.where(valid, sigmas, 1.0)
    rng = np.where(valid, ranges, 0.0)
    w = np.where(valid, 1.0 / sig, 0.0)
    count = _count(valid)
    code = np.zeros(B, dtype=np.int64)
    code[count < min_landmarks] = TOO_FEW
    tol = collinearity_tol if hint is None else min(collinearity_tol, HINTED_COLLINEARITY_TOL)
    code[(code == OK) & (_spread_ratio(px, py, valid, count) < tol)] = COLLINEAR
    linear, well = _linear(px, py, rng, sig, valid)
    code[(code == OK) & ~well] = ILL_CONDITIONED
    if bounds is None:
        lo, hi = np.full(2, -np.inf), np.full(2, np.inf)
    else:
        lo, hi = np.array([bounds[0], bounds[1]], dtype=float), np.array([bounds[2], bounds[3]], dtype=float)
    start = linear if hint is None else np.asarray(hint, dtype=float).reshape(B, 2)
    if hint is not None:  # as the scalar solver: a hint that is not a number gives no position
        code[(code == OK) & ~(np.isfinite(start[:, 0]) & np.isfinite(start[:, 1]))] = NO_SOLUTION
    start = clip(np.where(np.isfinite(start), start, 0.0), lo, hi)
    q = start.copy()
    go = np.nonzero(code == OK)[0]  # only the fixes still in the running are refined
    q[go] = _gauss_newton(
        start.take(go, axis=0), pos.take(go, axis=0), rng.take(go, axis=0), w.take(go, axis=0), lo, hi
    )
    code[(code == OK) & ~(np.isfinite(q[:, 0]) & np.isfinite(q[:, 1]))] = NO_SOLUTION

    dx, dy = q[:, 0:1] - px, q[:, 1:2] - py
    d = np.hypot(dx, dy)
    resid = np.where(valid, d - rng, 0.0)
    rms = np.sqrt(row_sum(resid * resid) / np.maximum(count, 1))
    chi2 = row_sum((resid * w) ** 2)
    if max_residual_m is not None:
        code[(code == OK) & (rms > max_residual_m)] = INCONSISTENT
    # The information matrix Σ w² u uᵀ of the unit vectors u (0 where a distance is 0), per entry.
    apart = d > 0
    ux = np.divide(dx, d, out=np.zeros_like(dx), where=apart) * valid
    uy = np.divide(dy, d, out=np.zeros_like(dy), where=apart) * valid
    ww = w * w
    vx, vy = ux * ww, uy * ww
    i00, i01, i10, i11 = col_sum(ux * vx), col_sum(ux * vy), col_sum(uy * vx), col_sum(uy * vy)
    det = i00 * i11 - i01 * i10
    code[(code == OK) & ~(det > 1e-12 * (i00 + i11) ** 2)] = ILL_CONDITIONED
    ok = code == OK
    det = np.where(ok, det, 1.0)
    cov = np.empty((B, 2, 2))
    cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 0], cov[:, 1, 1] = i11, -i01, -i10, i00
    cov = cov / det[:, None, None]
    xy = np.where(ok[:, None], clip(q, lo, hi), np.nan)
    cov = np.where(ok[:, None, None], cov, np.nan)
    return BatchFix(ok, xy, cov, np.where(ok, rms, np.nan), np.where(ok, chi2, np.nan), code)
