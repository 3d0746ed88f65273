"""Late fusion in bird's-eye view: cluster the agents' ground-plane detections, then merge.

Clustering is greedy and deterministic. Detections are ranked by score (descending), then
source, then input index. The best unassigned detection seeds a cluster; from every *other*
source it takes the nearest unassigned detection within the gate (a sender's own detector
already suppressed its duplicates, so two boxes of one sender are two pedestrians). The gate is
anisotropic: back-projecting a box's bottom edge onto the road has a depth error that grows
like range^2 / (f * camera height) per pixel of box error, along the line of sight, while the
bearing is accurate. With r = max(r_i, r_j) the range from the ego's camera, two detections are
within the gate when the across-sight component of their separation is at most
``max(gate_m, gate_rel * r)`` and the along-sight component at most
``max(gate_m, gate_rel * r, depth_gate_per_m2 * r^2)``; the default ``depth_gate_per_m2`` is one
pixel of box error for the default camera (1 / (277 px * 1.4 m)). A fixed gate would either
split far pedestrians or merge near neighbours.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agents.fusion.detections import FusionError, WorldDetections
from mavsim.metrics import bev_gate_m

METHODS = ("nms", "vote", "union")
DEPTH_GATE_PER_M2 = 1.0 / (277.0 * 1.4)
"""One pixel of box-bottom error in depth per squared metre of range (f 277 px, camera 1.4 m)."""


def rank_order(wd: WorldDetections) -> np.ndarray:
    """Indices by descending score, then ascending source, then input index."""
    return np.lexsort((np.arange(len(wd)), wd.source, -wd.score))


def _ego_xy(ego_xy_m: np.ndarray) -> np.ndarray:
    ego = np.asarray(ego_xy_m, dtype=np.float64).reshape(-1)
    if ego.shape != (2,) or not np.isfinite(ego).all():
        raise FusionError(f"ego_xy_m: expected 2 finite numbers x, y in m, got {ego_xy_m!r}")
    return ego


def cluster(
    wd: WorldDetections,
    *,
    ego_xy_m: np.ndarray,
    gate_m: float = 1.5,
    gate_rel: float = 0.08,
    depth_gate_per_m2: float = DEPTH_GATE_PER_M2,
) -> np.ndarray:
    """Cluster label per detection (see the module docstring); clusters numbered by seed rank.

    Args:
        wd: all detections (every source together).
        ego_xy_m: the ego camera's world x, y, m.
        gate_m: least association distance, m.
        gate_rel: association distance per metre of range from the ego.
        depth_gate_per_m2: along-sight gate per squared metre of range, 1/m.

    Returns:
        (n,) int labels 0..c-1; each cluster holds at most one detection per source.

    Raises:
        FusionError: bad ``ego_xy_m`` or negative gates.
    """
    ego = _ego_xy(ego_xy_m)
    if not (gate_m >= 0 and gate_rel >= 0 and depth_gate_per_m2 >= 0):
        raise FusionError(
            f"gate_m, gate_rel and depth_gate_per_m2: must be >= 0, got {gate_m}, {gate_rel}, "
            f"{depth_gate_per_m2}"
        )
    n = len(wd)
    labels = np.full(n, -1, np.int64)
    if n == 0:
        return labels
    xy, src = wd.foot_xy_m, wd.source
    order = rank_order(wd)
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n)
    dx = xy[:, None, 0] - xy[None, :, 0]
    dy = xy[:, None, 1] - xy[None, :, 1]
    dist = np.hypot(dx, dy)
    rel = xy - ego
    rng_m = np.hypot(rel[:, 0], rel[:, 1])
    r = np.maximum(rng_m[:, None], rng_m[None, :])
    # line of sight from the ego to the pair's midpoint
    mid = 0.5 * (rel[:, None, :] + rel[None, :, :])
    norm = np.maximum(np.hypot(mid[..., 0], mid[..., 1]), 1e-9)
    along = np.abs(dx * mid[..., 0] + dy * mid[..., 1]) / norm
    across = np.abs(dx * mid[..., 1] - dy * mid[..., 0]) / norm
    gate = bev_gate_m(r, gate_m, gate_rel)
    gate_along = np.maximum(gate, depth_gate_per_m2 * r**2)
    compatible = (across <= gate) & (along <= gate_along) & (src[:, None] != src[None, :])
    next_label = 0
    for i in order:  # one pass per cluster seed; each pass is vectorised over detections
        if labels[i] >= 0:
            continue
        labels[i] = next_label
        cand = np.flatnonzero(compatible[i] & (labels < 0))
        if cand.size:
            cand = cand[np.lexsort((rank[cand], dist[i, cand], src[cand]))]
            first = np.ones(cand.size, bool)
            first[1:] = src[cand][1:] != src[cand][:-1]
            labels[cand[first]] = next_label
        next_label += 1
    return labels


def fuse(
    detections: Sequence[WorldDetections] | WorldDetections,
    method: str = "nms",
    *,
    ego_xy_m: np.ndarray,
    gate_m: float = 1.5,
    gate_rel: float = 0.08,
    depth_gate_per_m2: float = DEPTH_GATE_PER_M2,
    min_votes: int = 2,
    ego_source: int = 0,
    ego_keep_score: float = 0.6,
    prefer_ego: bool = True,
) -> WorldDetections:
    """Fuse the ego's and the helpers' ground-plane detections into one set.

    Methods:
        ``"nms"``: one detection per cluster: the ego's own member where the ego detected it
            (its position comes from its own camera, not from a back-projection across
            another vehicle's pose), else the best (highest score) member, as it is; its score
            is the cluster's best score. ``prefer_ego=False``: always the best member (the
            classic NMS).
        ``"vote"``: majority voting: keep a cluster seen by at least ``min_votes`` distinct
            sources, or seen by the ego alone with score >= ``ego_keep_score``; its position,
            height and width are the score-weighted means of its members, its score the best
            member's score, its source and image box the best member's.
        ``"union"``: no fusion; every detection.

    Args:
        detections: one ``WorldDetections`` per agent (or already concatenated).
        method: one of ``"nms"``, ``"vote"``, ``"union"``.
        ego_xy_m: the ego camera's world x, y, m (gate ranges are measured from it).
        gate_m: least association distance, m.
        gate_rel: association distance per metre of range from the ego.
        depth_gate_per_m2: along-sight gate per squared metre of range (see ``cluster``).
        min_votes: distinct sources a ``"vote"`` cluster needs, >= 1.
        ego_source: the ego's agent index.
        ego_keep_score: least score of an ego-only cluster that ``"vote"`` keeps.
        prefer_ego: ``"nms"`` keeps the ego's member of a cluster (default True).

    Returns:
        The fused detections ranked by descending score, then source (deterministic).

    Raises:
        FusionError: unknown method, ``min_votes`` < 1, bad ``ego_xy_m`` or gates.
    """
    if method not in METHODS:
        raise FusionError(f"method: {method!r} is not one of {', '.join(METHODS)}")
    if isinstance(min_votes, bool) or not isinstance(min_votes, int | np.integer) or min_votes < 1:
        raise FusionError(f"min_votes: must be an integer >= 1, got {min_votes!r}")
    wd = (
        detections
        if isinstance(detections, WorldDetections)
        else WorldDetections.concat(list(detections))
    )
    labels = cluster(
        wd,
        ego_xy_m=ego_xy_m,
        gate_m=gate_m,
        gate_rel=gate_rel,
        depth_gate_per_m2=depth_gate_per_m2,
    )
    if method == "union":
        return wd.take(rank_order(wd))
    n_clusters = int(labels.max()) + 1 if len(wd) else 0
    order = rank_order(wd)
    # a cluster's seed is its first member in rank order
    seed = order[np.unique(labels[order], return_index=True)[1]]
    if method == "nms":
        if not prefer_ego:
            return wd.take(seed)
        rep = seed.copy()
        ego_idx = np.flatnonzero(wd.source == ego_source)
        rep[labels[ego_idx]] = ego_idx  # at most one ego member per cluster
        best = wd.score[seed]
        out = wd.take(rep)
        out = WorldDetections(
            out.foot_xy_m, out.height_m, out.width_m, best, out.source, out.box_xyxy_px
        )
        return out.take(rank_order(out))
    votes = np.bincount(labels, minlength=n_clusters)  # one member per source
    ego_only = (votes == 1) & (wd.source[seed] == ego_source)
    keep = (votes >= min_votes) | (ego_only & (wd.score[seed] >= ego_keep_score))
    w = wd.score
    w_sum = np.bincount(labels, weights=w, minlength=n_clusters)
    uniform = w_sum <= 0
    weight = np.where(uniform[labels], 1.0, w) / np.where(uniform, votes, w_sum)[labels]

    def mean(values: np.ndarray) -> np.ndarray:
        return np.bincount(labels, weights=weight * values, minlength=n_clusters)

    fused = WorldDetections(
        np.stack([mean(wd.foot_xy_m[:, 0]), mean(wd.foot_xy_m[:, 1])], axis=1),
        mean(wd.height_m),
        mean(wd.width_m),
        wd.score[seed],
        wd.source[seed],
        wd.box_xyxy_px[seed],
    )
    return fused.take(np.flatnonzero(keep))
