"""The episode score's bird's-eye-view rules on truth prepared once per step.

Every detection source of a step (the ego alone, the fused set, each helper, each EGO+Hk pair)
is matched against the same truth by the same three rules of ``mavsim.metrics``: ``match_bev``
against the seen truth with the unseen truth as ignore regions, ``match_bev_iou`` at each
footprint-IoU threshold (the same truth and ignore regions), and ``match_bev`` against all the
truth. ``BevTruth.prepare`` computes what depends on the truth alone (gates, line-of-sight
directions, footprint boxes) once; ``match_bev_rules`` then matches one source by every rule
in one compiled call (``mavsim.metrics_kernel``) and gives the matches of the separate calls,
element for element (tests/test_metrics_matching.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavsim.metrics import (
    DEFAULT_FOOTPRINT_M,
    Match,
    MetricsError,
    _gates,
    _origin,
    _points,
    _score_order,
    _scores,
)
from mavsim.metrics_kernel import bev_rules

_NO_U = np.zeros((0, 2))
_NO_GATE = np.zeros(0)


@dataclass(frozen=True)
class BevTruth:
    """One step's truth foot points, prepared for matching many prediction sets.

    Attributes:
        xy: (p, 2) true foot points, m.
        gt_cols: indices of the seen points (the ground truth).
        ign_cols: indices of the unseen points (the ignore regions).
        gate: (p,) ``bev_gate_m`` of each point's range from the origin, m.
        u: (p, 2) unit line of sight from the origin to each point (depth gate only).
        gate_along: (p,) the gate along that line (depth gate only), m.
        boxes: (p, 4) footprint boxes, m.
        area: (p,) their areas, m^2.
        footprint_m: footprint side, m.
    """

    xy: np.ndarray
    gt_cols: np.ndarray
    ign_cols: np.ndarray
    gate: np.ndarray
    u: np.ndarray | None
    gate_along: np.ndarray | None
    boxes: np.ndarray
    area: np.ndarray
    footprint_m: float

    @classmethod
    def prepare(
        cls,
        truth_xy_m: np.ndarray,
        seen: np.ndarray,
        origin_xy_m: np.ndarray,
        depth_gate_per_m2: float = 0.0,
        footprint_m: float = DEFAULT_FOOTPRINT_M,
        gate_m: float = 1.5,
        gate_rel: float = 0.08,
    ) -> BevTruth:
        """Validate and prepare; the arguments are those of ``match_bev`` / ``match_bev_iou``.

        Raises:
            MetricsError: bad shapes, non-finite values, negative gates, footprint <= 0.
        """
        xy = _points("truth_xy_m", truth_xy_m)
        origin = _origin(origin_xy_m)
        seen_b = np.asarray(seen, dtype=bool).reshape(-1)
        if seen_b.shape[0] != xy.shape[0]:
            raise MetricsError(f"seen: expected {xy.shape[0]} flags, got {seen_b.shape[0]}")
        if not footprint_m > 0:
            raise MetricsError(f"footprint_m: must be > 0, got {footprint_m}")
        gate, u, gate_along = _gates(xy, origin, gate_m, gate_rel, depth_gate_per_m2)
        half = 0.5 * footprint_m
        boxes = np.concatenate([xy - half, xy + half], axis=1)
        area = np.clip(boxes[:, 2] - boxes[:, 0], 0.0, None) * np.clip(
            boxes[:, 3] - boxes[:, 1], 0.0, None
        )
        return cls(
            xy,
            np.flatnonzero(seen_b),
            np.flatnonzero(~seen_b),
            gate,
            u,
            gate_along,
            boxes,
            area,
            float(footprint_m),
        )

    @property
    def n_seen(self) -> int:
        """How many points are ground truth (seen)."""
        return int(self.gt_cols.size)

    def __len__(self) -> int:
        return int(self.xy.shape[0])


@dataclass(frozen=True)
class BevMatches:
    """One prediction set matched against one ``BevTruth`` by every rule.

    Attributes:
        primary: ``match_bev`` against the seen truth, the unseen truth ignore regions.
        by_iou: threshold -> ``match_bev_iou`` against the same truth and ignore regions.
        all: ``match_bev`` against all the truth, no ignore regions.
    """

    primary: Match
    by_iou: dict[float, Match]
    all: Match


def match_bev_rules(
    pred_xy_m: np.ndarray,
    pred_scores: np.ndarray,
    truth: BevTruth,
    iou_thresholds: tuple[float, ...] = (),
) -> BevMatches:
    """The three rules' matches of predictions ``pred_xy_m`` (n, 2) with ``pred_scores`` (n,)
    against ``truth``, from one set of pairwise distances and footprint intersections.

    Raises:
        MetricsError: bad shapes, non-finite values or a threshold outside (0, 1].
    """
    pred = _points("pred_xy_m", pred_xy_m)
    scores = _scores("pred_scores", pred_scores, pred.shape[0])
    for t in iou_thresholds:
        if not 0.0 < t <= 1.0:
            raise MetricsError(f"iou_threshold: must be in (0, 1], got {t}")
    order = _score_order(scores)
    thr = np.asarray(iou_thresholds, dtype=np.float64).reshape(-1)
    out = bev_rules(
        pred,
        order.astype(np.int64),
        truth.xy,
        truth.gate,
        _NO_U if truth.u is None else truth.u,
        _NO_GATE if truth.gate_along is None else truth.gate_along,
        truth.u is not None,
        truth.gt_cols.astype(np.int64),
        truth.ign_cols.astype(np.int64),
        0.5 * truth.footprint_m,
        truth.boxes,
        truth.area,
        thr,
    )
    p_gi, p_err, p_iou, p_ign, a_gi, a_err, a_iou, t_gi, t_val, t_ign = out
    primary = Match(tp=p_gi >= 0, gt_index=p_gi, iou=p_iou, error_m=p_err, ignored=p_ign)
    every = Match(tp=a_gi >= 0, gt_index=a_gi, iou=a_iou, error_m=a_err, ignored=None)
    by_iou = {
        t: Match(tp=t_gi[i] >= 0, gt_index=t_gi[i], iou=t_val[i], ignored=t_ign[i])
        for i, t in enumerate(iou_thresholds)
    }
    return BevMatches(primary, by_iou, every)
