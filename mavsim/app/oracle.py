"""Hindsight reference policies: ``oracle`` and ``anti-oracle`` (docs/SELECTION.md).

A first pass over the same seed (``policy: all`` with a perfect radio, so every volunteer's
detections reach the ego on every step) records, per step, the ego's own ground-plane
detections, each volunteer's delivered detections and the cooperative truth. For every
decision the ego made, the window it governs is the CP interval that starts when the grants
take effect (decision step + 2: the grant arrives a step later, the helper's data a step after
that). Over that window the oracle picks the M volunteers whose detections, fused with the
ego's as the episode fuses them, give the highest pooled cooperative F1 (bird's-eye view,
the episode's primary metric); the anti-oracle the lowest. Exact enumeration where
C(N, M) <= ``EXACT_MAX_SUBSETS``, greedy (add the volunteer that moves F1 most, M times)
beyond. The second pass plays the episode with those helpers (radio and all): the
difference between the two is the experiment's power to tell a good selection from a bad one.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.fusion import WorldDetections, fuse
from mavsim.app.hosts import EGO
from mavsim.errors import UserError
from mavsim.metrics import match_bev
from mavsim.scene.schema import Scene

HINDSIGHT_POLICIES = ("oracle", "anti-oracle")
EXACT_MAX_SUBSETS = 252  # C(10, 5)
GRANT_DELAY_STEPS = 2
_PROBES: dict[str, list[_ProbeStep]] = {}
_PROBE_CACHE_MAX = 8
_MEMOS: dict[str, dict[tuple[int, tuple[str, ...]], dict[tuple[str, ...], float]]] = {}


@dataclass
class _ProbeStep:
    k: int
    own: WorldDetections
    received: dict[str, WorldDetections]
    truth_xy: np.ndarray
    ignore_xy: np.ndarray
    ego_xy: np.ndarray
    decided: bool
    candidates: tuple[str, ...]


def probe_scene(scene: Scene) -> Scene:
    """The first pass: every volunteer selected, a perfect radio, same seed and world."""
    ep = scene.episode.model_copy(update={"policy": "all"})
    radio = scene.radio.model_copy(update={"ideal": True})
    cp = scene.cp.model_copy(update={"select": scene.cp.volunteers})
    return scene.model_copy(update={"episode": ep, "radio": radio, "cp": cp})


def _probe(scene: Scene, detector: Any) -> list[_ProbeStep]:
    from mavsim.app.episode import Episode

    probe = probe_scene(scene)
    key = probe.model_dump_json()
    if key in _PROBES:
        return _PROBES[key]
    steps: list[_ProbeStep] = []

    class _Recording(Episode):
        def _score_and_record(self, score: Any, step: Any) -> None:
            super()._score_and_record(score, step)
            ego = step.thought.ego
            t = step.truth
            seen = t["visible_any"]
            steps.append(
                _ProbeStep(
                    step.k,
                    ego.own_world,
                    dict(ego.received),
                    t["feet_xy_m"][seen],
                    t["feet_xy_m"][~seen],
                    np.array([step.ego_pose.x_m, step.ego_pose.y_m]),
                    ego.selection is not None or bool(ego.candidates),
                    tuple(ego.candidates),
                )
            )

    _Recording(probe, detector=detector).run()
    if len(_PROBES) >= _PROBE_CACHE_MAX:
        _PROBES.pop(next(iter(_PROBES)))
    _PROBES[key] = steps
    return steps


def _counts(steps: list[_ProbeStep], chosen: tuple[str, ...], fusion: str) -> tuple[int, int, int]:
    """Pooled (TP, FP, FN) of the ego fused with ``chosen`` over ``steps``."""
    tp = fp = fn = 0
    for st in steps:
        parts = [st.own, *(st.received[h] for h in chosen if h in st.received)]
        fused = fuse(parts, fusion, ego_xy_m=st.ego_xy)
        m = match_bev(
            fused.foot_xy_m,
            fused.score,
            st.truth_xy,
            origin_xy_m=st.ego_xy,
            ignore_xy_m=st.ignore_xy,
            depth_gate_per_m2=_DEPTH[0],
        )
        n_tp = int(np.count_nonzero(m.tp))
        tp += n_tp
        fp += int(np.count_nonzero(m.kept())) - n_tp
        fn += len(st.truth_xy) - n_tp
    return tp, fp, fn


_DEPTH = [0.0]


def _f1(c: tuple[int, int, int]) -> float:
    tp, fp, fn = c
    return 2 * tp / (2 * tp + fp + fn) if 2 * tp + fp + fn else 1.0


def best_subset(
    steps: list[_ProbeStep],
    names: tuple[str, ...],
    m: int,
    fusion: str,
    maximise: bool,
    memo: dict[tuple[str, ...], float] | None = None,
) -> tuple[tuple[str, ...], float, str]:
    """The M of ``names`` with the highest (``maximise``) or lowest pooled F1 over ``steps``;
    returns (helpers, F1, "exact" or "greedy"). ``memo`` keeps each subset's F1 (the oracle
    and the anti-oracle of one window share it)."""
    sign = 1.0 if maximise else -1.0
    m = min(m, len(names))
    if m <= 0:
        return (), _f1(_counts(steps, (), fusion)), "exact"
    if math.comb(len(names), m) <= EXACT_MAX_SUBSETS:
        best, best_v = (), -math.inf
        for sub in itertools.combinations(names, m):
            if memo is not None and sub in memo:
                f = memo[sub]
            else:
                f = _f1(_counts(steps, sub, fusion))
                if memo is not None:
                    memo[sub] = f
            v = sign * f
            if v > best_v:
                best, best_v = sub, v
        return best, sign * best_v, "exact"
    chosen: list[str] = []
    for _ in range(m):
        rest = [n for n in names if n not in chosen]
        vals = [sign * _f1(_counts(steps, (*chosen, n), fusion)) for n in rest]
        chosen.append(rest[int(np.argmax(vals))])
    return tuple(chosen), _f1(_counts(steps, tuple(chosen), fusion)), "greedy"


def hindsight_schedule(scene: Scene, detector: Any, maximise: bool) -> dict[int, tuple[str, ...]]:
    """Decision step -> the helpers the oracle (``maximise``) or anti-oracle picks."""
    cam = scene.camera
    _DEPTH[0] = 1.0 / (cam.focal_px * cam.mount_height_m)
    steps = _probe(scene, detector)
    key = probe_scene(scene).model_dump_json()
    memos = _MEMOS.setdefault(key, {})
    if len(_MEMOS) > _PROBE_CACHE_MAX:
        _MEMOS.pop(next(iter(_MEMOS)))
    interval = max(1, round(scene.cp.interval_s / scene.cp.dt_s))
    by_k = {st.k: st for st in steps}
    out: dict[int, tuple[str, ...]] = {}
    for st in steps:
        if not st.decided:
            continue
        lo = st.k + GRANT_DELAY_STEPS
        window = [by_k[k] for k in range(lo, lo + interval) if k in by_k]
        names = st.candidates or tuple(f"vehicle_{i + 1}" for i in range(scene.cp.volunteers))
        memo = memos.setdefault((st.k, names), {})
        chosen, _f, _how = best_subset(
            window, names, scene.cp.select, scene.episode.fusion, maximise, memo
        )
        out[st.k] = chosen
    return out


def prepare(episode: Any) -> None:
    """Give an oracle / anti-oracle episode's ego its hindsight schedule (a first pass)."""
    scene = episode.scene
    host = episode.host
    behaviours = getattr(host, "behaviours", None)
    detector = getattr(host, "detector", None)
    if behaviours is None or EGO not in behaviours or detector is None:
        raise UserError(
            f"episode.policy {scene.episode.policy}: needs the agents in this process "
            "(not distributed): its hindsight pass replays the seed with the same detector"
        )
    ego = behaviours[EGO]
    if getattr(ego, "schedule", None) is None:
        ego.schedule = hindsight_schedule(scene, detector, scene.episode.policy == "oracle")
