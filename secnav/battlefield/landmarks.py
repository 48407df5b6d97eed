"""Stage 3, landmarks: places in the clusters' rings that meet the visibility guarantee along every path.

A greedy maximum-coverage placement (:class:`~secnav.battlefield.visibility.Coverage`), then one-landmark
moves (:class:`~secnav.battlefield.visibility.Sights`) until every sample point sees enough; a layout
where that fails is dropped.
"""

from __future__ import annotations

import numpy as np

from secnav.battlefield.layout import Layout, LayoutRejectedError, sample_points
from secnav.battlefield.params import BattlefieldParams
from secnav.battlefield.polylines import distance_to_polylines, round_cm
from secnav.battlefield.visibility import Coverage, Sights
from secnav.description.geometry import angle_off


def allowed_places(
    xy: np.ndarray, c: int, centroids: np.ndarray, p: BattlefieldParams, polylines: list[np.ndarray]
) -> np.ndarray:
    """Which places (K, 2) may hold a landmark of cluster c: on the map (footprint included), off
    every corridor, and nearer to c's centroid than to any other (so the clusters stay apart)."""
    lim = p.landmark_footprint_bound_m + 1.0
    ok = np.all((xy >= lim) & (xy <= p.map_size_m - lim), axis=1)
    d = np.sum((xy[:, None, :] - centroids[None, :, :]) ** 2, axis=2)
    ok &= np.argmin(d, axis=1) == c
    return ok & (distance_to_polylines(xy, polylines) >= p.landmark_corridor_distance_m)


def _ring(rng: np.random.Generator, centre: np.ndarray, p: BattlefieldParams, n: int) -> np.ndarray:
    """``n`` random positions, uniform over the annulus around ``centre``."""
    r_lo, r_hi = p.ring_radius_m
    ang = rng.uniform(-np.pi, np.pi, n)
    rad = np.sqrt(rng.uniform(r_lo**2, r_hi**2, n))
    return round_cm(centre + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1))


def _allowed_ring(rng: np.random.Generator, lay: Layout, p: BattlefieldParams, c: int, n: int) -> np.ndarray:
    """The allowed ones of ``n`` random places in cluster c's ring."""
    ring = _ring(rng, lay.centroids[c], p, n)
    return ring[allowed_places(ring, c, lay.centroids, p, lay.polylines)]


def _best_candidate(cov: Coverage, allowed: np.ndarray, jitter: np.ndarray, p: BattlefieldParams) -> int:
    """The allowed candidate that most reduces the total shortfall, among the best few by estimated gain."""
    gain = cov.gains() + jitter
    gain[~allowed] = -np.inf
    top = [int(k) for k in np.argsort(-gain, kind="stable")[: p.greedy_top_k] if np.isfinite(gain[k])]
    if not top:
        raise LayoutRejectedError("landmark ring")
    scored = [(int(cov.deficit(*cov.counts_with(k)).sum()), -gain[k], k) for k in top]
    return min(scored)[2]


def greedy_placement(
    rng: np.random.Generator, lay: Layout, p: BattlefieldParams, xy: np.ndarray, hd: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Landmark places that give the sample points ``(xy, hd)`` as many landmarks in range and in view as it can.

    Greedy maximum coverage: candidates are random allowed places in every cluster's ring; the
    landmarks are added one at a time, each at the candidate that most reduces the total shortfall
    (the best few by estimated gain are evaluated exactly), keeping every cluster at
    ``n_landmarks // n_clusters`` or one more. Returns positions and cluster indices, by cluster.
    """
    n_c = len(lay.centroids)
    lo, extra = divmod(p.n_landmarks, n_c)
    hi = lo + (1 if extra else 0)
    cand, cand_c = [], []
    for c in range(n_c):
        ring = _allowed_ring(rng, lay, p, c, p.ring_candidates)
        if len(ring) < lo:
            raise LayoutRejectedError("landmark ring")
        cand.append(ring)
        cand_c.append(np.full(len(ring), c))
    cxy = np.concatenate(cand)
    ccl = np.concatenate(cand_c)
    cov = Coverage(xy, hd, cxy, p)
    jitter = rng.uniform(0, 0.5, len(cxy))  # breaks ties between equally good candidates at random
    count = np.zeros(n_c, dtype=int)
    for _ in range(p.n_landmarks):
        n_extra = int(np.sum(count > lo))
        room = count < (hi if n_extra < extra else lo)
        if np.maximum(lo - count, 0).sum() >= p.n_landmarks - len(cov.placed):
            room = count < lo
        spaced = np.ones(len(cxy), dtype=bool)
        for j in cov.placed:
            spaced &= np.sum((cxy - cxy[j]) ** 2, axis=1) >= p.landmark_min_spacing_m**2
        k = _best_candidate(cov, spaced & room[ccl], jitter, p)
        cov.add(k)
        count[ccl[k]] += 1
    placed = np.array(cov.placed)
    order = np.argsort(ccl[placed], kind="stable")
    return cxy[placed[order]], ccl[placed[order]]


def _move_one(
    rng: np.random.Generator,
    st: Sights,
    q: int,
    lay: Layout,
    p: BattlefieldParams,
    pool: list[np.ndarray],
    cluster: np.ndarray,
) -> None:
    """Move one landmark of a cluster near the short point q into q's view, if that does not make things worse.

    Takes a cluster within reach of q and one of its landmarks not in q's view, evaluates up to
    ``repair_tries`` pool places of the cluster's ring inside q's view, and keeps the best if the
    total shortfall does not grow (so the search also drifts along plateaus).
    """
    xq, hq = st.xy[q], st.hd[q]
    reach = p.max_range_m + p.ring_radius_m[1]
    dist_c = np.hypot(*(lay.centroids - xq).T)
    near = [int(c) for c in np.argsort(dist_c, kind="stable")[: p.repair_clusters] if dist_c[c] <= reach]
    c = near[int(rng.integers(len(near)))]
    rel = pool[c] - xq
    idx = np.nonzero(
        (rel[:, 0] ** 2 + rel[:, 1] ** 2 <= p.max_range_m**2)
        & (angle_off(np.arctan2(rel[:, 1], rel[:, 0]), hq) <= st.half_fov)
    )[0]
    members = np.nonzero((cluster == c) & ~st.seen_in_view(q))[0]
    if not len(idx) or not len(members):
        return
    i = int(members[int(rng.integers(len(members)))])
    others = np.delete(st.pos, i, axis=0)
    best: tuple | None = None
    tried = 0
    for k in rng.permutation(idx):
        if np.sum((others - pool[c][k]) ** 2, axis=1).min() < p.landmark_min_spacing_m**2:
            continue
        delta, update = st.evaluate(i, pool[c][k])
        if best is None or delta < best[0]:
            best = (delta, update)
        tried += 1
        if tried == p.repair_tries:
            break
    if best is not None and best[0] <= 0:
        st.apply(best[1])


def place_landmarks(rng: np.random.Generator, lay: Layout, p: BattlefieldParams) -> None:
    """Place the landmarks (:func:`greedy_placement`), then move them one at a time (up to ``max_repairs``
    moves, each from a sample point that sees too few) until the visibility guarantee holds.

    Sets ``lay.lm_xy`` and ``lay.lm_cluster``; raises :class:`LayoutRejectedError` if the guarantee still fails.
    """
    xy, hd = sample_points(lay, p)
    pos, cluster = greedy_placement(rng, lay, p, xy, hd)
    st = Sights(xy, hd, pos, p)
    pool = [_allowed_ring(rng, lay, p, c, p.repair_pool) for c in range(len(lay.centroids))]
    for _ in range(p.max_repairs):
        bad = np.nonzero(st.deficit)[0]
        if not len(bad):
            break
        q = int(bad[int(rng.integers(len(bad)))])
        _move_one(rng, st, q, lay, p, pool, cluster)
    lay.lm_xy, lay.lm_cluster = st.pos, cluster
    if st.deficit.any():
        raise LayoutRejectedError("visibility")
