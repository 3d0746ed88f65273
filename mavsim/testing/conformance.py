"""Conformance checks for user-written parts, in the spirit of PettingZoo's ``api_test``: each
runs the part on random and edge-case inputs and raises ``ConformanceError`` saying what is
wrong and how to fix it.

- ``check_agent_behaviour(cls)``: in real episodes (a Scenario, then the same with a dead
  radio, forced drops and a delay): valid images and actions at every step, the same actions
  for the same seed, no global RNG, bounded time per call.
- ``check_detector(cls)``: rendered, random and flat images, batches and single images: valid
  ``Detections``, input validation, batch-independent and repeatable results, no global RNG,
  bounded time.
- ``check_selection_solver(fn)`` / ``check_allocation_solver(fn)``: ``fn(problem, rng=rng)``
  on random and edge-case instances: feasible results that report their own objective, the
  same result for the same seed, no global RNG, bounded time.

"No global RNG" is checked by comparing the state of numpy's legacy global generator, of
``random`` and (when loaded) of torch's before and after every call: a part that draws from
them changes it. Determinism is checked by running twice with the same seed.
"""

from __future__ import annotations

import inspect
import math
import random
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

EPISODE_STEPS = 9
"""Steps of each episode ``check_agent_behaviour`` runs (CP interval 0.5 s: requests at steps 0
and 5, decisions at steps 3 and 8, grants in between)."""


class ConformanceError(AssertionError):
    """A part breaks its contract; the message says what and how to fix it."""


# ---- shared helpers --------------------------------------------------------------------------
def _rng_states() -> dict[str, Any]:
    legacy = np.random.get_state()  # noqa: NPY002 - watching the legacy global generator
    states: dict[str, Any] = {"numpy": legacy, "random": random.getstate()}
    torch = sys.modules.get("torch")
    if torch is not None:
        states["torch"] = torch.random.get_rng_state()
    return states


def _changed(before: dict[str, Any], after: dict[str, Any]) -> list[str]:
    out = []
    b, a = before["numpy"], after["numpy"]
    if b[0] != a[0] or not np.array_equal(b[1], a[1]) or tuple(b[2:]) != tuple(a[2:]):
        out.append("numpy's global np.random.*")
    if before["random"] != after["random"]:
        out.append("the random module")
    if (
        "torch" in before
        and "torch" in after
        and not bool((before["torch"] == after["torch"]).all())
    ):
        out.append("torch's global generator")
    return out


@contextmanager
def _no_global_rng(what: str) -> Iterator[None]:
    before = _rng_states()
    yield
    used = _changed(before, _rng_states())
    if used:
        raise ConformanceError(
            f"{what} drew from {' and '.join(used)}: results then depend on whatever else ran "
            "before. Fix: draw from the np.random.Generator you were given (self.rng, or the "
            "rng argument), e.g. self.rng.random() instead of np.random.random(); for torch "
            "pass a torch.Generator seeded from it"
        )


def _call(what: str, fn: Callable[..., Any], *args: Any, **kw: Any) -> Any:
    """``fn(*args)`` under the global-RNG watch; its exceptions become a ConformanceError."""
    with _no_global_rng(what):
        try:
            return fn(*args, **kw)
        except ConformanceError:
            raise
        except Exception as exc:
            raise ConformanceError(
                f"{what} raised {type(exc).__name__}: {exc}. Fix: it must handle this input "
                "(see the check's docstring for the inputs it is given)"
            ) from exc


def _same(a: Any, b: Any) -> bool:
    """Deep equality of actions / results (arrays elementwise, NaN equal to NaN)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        if a.shape != b.shape:
            return False
        if a.dtype.kind in "fc" or b.dtype.kind in "fc":
            return bool(np.array_equal(a, b, equal_nan=True))
        return bool(np.array_equal(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def _takes_rng(fn: Callable[..., Any]) -> bool:
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return True
    return "rng" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


def _name(obj: Any) -> str:
    return getattr(obj, "__qualname__", None) or type(obj).__qualname__


def _require_concrete(cls: type) -> None:
    """Raise ``ConformanceError`` naming the methods an abstract class still lacks."""
    if inspect.isabstract(cls):
        missing = ", ".join(sorted(getattr(cls, "__abstractmethods__", ())))
        raise ConformanceError(f"{_name(cls)} is abstract. Fix: implement {missing}")


# ---- agent behaviours ------------------------------------------------------------------------
class _Checked:
    """Wraps a behaviour: validates each call's output, watches the global RNG, times it."""

    def __init__(self, inner: Any, spaces: dict[str, Any], log: list[Any], max_call_s: float):
        self._inner, self._spaces, self._log, self._max_call_s = inner, spaces, log, max_call_s
        self._k = 0
        self._asked = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def reset(self) -> None:
        self._k = 0
        _call(f"{_name(type(self._inner))}.reset()", self._inner.reset)

    def _timed(self, what: str, fn: Callable[..., Any], *args: Any) -> Any:
        t0 = time.perf_counter()
        out = _call(what, fn, *args)
        took = time.perf_counter() - t0
        if took > self._max_call_s:
            raise ConformanceError(
                f"{what} took {took:.2f} s (allowed {self._max_call_s:g} s per call): an agent "
                "thinks once per 0.1 s step. Fix: precompute in __init__/reset, vectorise, or "
                "raise max_call_s if your machine is slow"
            )
        return out

    def images_to_detect(self, obs: dict[str, Any], info: dict[str, Any]) -> list[np.ndarray]:
        me = self._inner.name
        what = f"{_name(type(self._inner))}.images_to_detect (agent {me}, step {self._k})"
        images = self._timed(what, self._inner.images_to_detect, obs, info)
        if not isinstance(images, list):
            raise ConformanceError(
                f"{what} returned {type(images).__name__}; it must return a list of images "
                "(an empty list for none). Fix: return [obs['image']] or []"
            )
        for i, im in enumerate(images):
            ok = isinstance(im, np.ndarray) and im.dtype == np.uint8 and im.ndim == 3
            if not ok or im.shape[-1] != 3:
                got = f"{im.dtype} {im.shape}" if isinstance(im, np.ndarray) else type(im).__name__
                raise ConformanceError(
                    f"{what}: image {i} is {got}; images must be (H, W, 3) uint8 RGB arrays "
                    "(obs['image'] is one). Fix: convert with np.asarray(img, np.uint8)"
                )
        self._asked = len(images)
        return images

    def act(self, obs: dict[str, Any], info: dict[str, Any], detections: list[Any]) -> Any:
        me = self._inner.name
        what = f"{_name(type(self._inner))}.act (agent {me}, step {self._k})"
        action = self._timed(what, self._inner.act, obs, info, detections)
        space = self._spaces[me]
        if not isinstance(action, dict):
            raise ConformanceError(
                f"{what} returned {type(action).__name__}; it must return a dict, a sample of "
                f"env.action_space({me!r}) with keys {sorted(space.spaces)}"
            )
        missing = sorted(set(space.spaces) - set(action))
        extra = sorted(set(action) - set(space.spaces))
        if missing or extra:
            raise ConformanceError(
                f"{what}: action keys wrong (missing {missing}, unknown {extra}); the action "
                f"space of {me} has {sorted(space.spaces)}. Fix: start from "
                "env.action_space(agent).sample() or the shipped behaviour's act()"
            )
        for key, sub in space.spaces.items():
            if not sub.contains(np.asarray(action[key]).astype(sub.dtype, copy=False)) or (
                np.asarray(action[key]).shape != (sub.shape or ())
            ):
                raise ConformanceError(
                    f"{what}: action[{key!r}] = {_short(action[key])} is outside its space "
                    f"{sub}. Fix: clip to the bounds and keep the shape and dtype (pack boxes "
                    "with mavsim.env.spaces.pack_boxes)"
                )
        self._log.append((self._k, me, action))
        self._k += 1
        return action


def _short(value: Any) -> str:
    text = np.array2string(np.asarray(value), threshold=6, precision=3)
    return text if len(text) < 80 else text[:77] + "..."


def _behaviour_scenes(role: str) -> list[Any]:
    from mavsim.testing.faults import dead_radio, extra_delay, forced_drops
    from mavsim.testing.scenario import Scenario

    def base() -> Any:
        return (
            Scenario(fog_mor_m=60, steps=EPISODE_STEPS, interval_s=0.5)
            .helper(ahead_m=35, lane=2)
            .helper(ahead_m=60, lane=0)
            .helper(ahead_m=90, lane=1)
            .truck(ahead_m=20, lane=1)
            .pedestrian(ahead_m=50)
            .pedestrian(ahead_m=75, side="left", crossing_mps=1.2)
            .pedestrian(ahead_m=110, offset_m=3.0)
        )

    faulty = base().fault(
        dead_radio("vehicle_1"),
        forced_drops("collision", sender="vehicle_2", probability=0.5),
        extra_delay(2, sender="ego", receiver="vehicle_3"),
    )
    del role
    return [base().build(), faulty.build()]


def check_agent_behaviour(
    cls: type,
    *,
    role: str | None = None,
    seed: int = 0,
    max_call_s: float = 1.0,
    detector: Any = None,
) -> None:
    """Check a behaviour class in real episodes; raises ``ConformanceError`` with the fix.

    Args:
        cls: an ``agents.behaviour.base.AgentBehaviour`` subclass.
        role: ``ego`` or ``helper`` (default: ego for ``EgoAgent`` subclasses).
        seed: the episodes' seed.
        max_call_s: the longest one ``images_to_detect`` / ``act`` call may take.
        detector: the detector (default: the scene's, built once).
    """
    from agents.behaviour.base import AgentBehaviour
    from agents.behaviour.ego import EgoAgent
    from mavsim.env import CooperativePerceptionEnv
    from mavsim.testing.run import make_behaviours, run_episode

    if not (isinstance(cls, type) and issubclass(cls, AgentBehaviour)):
        raise ConformanceError(
            f"{_name(cls)} is not an AgentBehaviour subclass. Fix: class "
            f"{getattr(cls, '__name__', 'Mine')}(agents.behaviour.base.AgentBehaviour) "
            "implementing images_to_detect(obs, info) and act(obs, info, detections)"
        )
    _require_concrete(cls)
    role = role or ("ego" if issubclass(cls, EgoAgent) else "helper")
    if role not in ("ego", "helper"):
        raise ConformanceError(f"role {role!r}: allowed ego, helper")
    if role == "ego" and not issubclass(cls, EgoAgent):
        raise ConformanceError(
            f"{_name(cls)} as the ego: the episode reads the ego's report (.last, an EgoStep). "
            "Fix: subclass agents.behaviour.ego.EgoAgent and override what you change"
        )
    for scene in _behaviour_scenes(role):
        runs = []
        # the faulty scene twice (the global generators seeded differently each time): the
        # same actions for the same seed
        for global_seed in (1, 2) if scene.radio.faults.any else (1,):
            np.random.seed(global_seed)  # noqa: NPY002 - a user's global use would show
            random.seed(global_seed)
            env = CooperativePerceptionEnv(scene)
            spaces = {a: env.action_space(a) for a in env.possible_agents}
            agents = env.possible_agents
            chosen = [a for a in agents if (a == "ego") == (role == "ego")]
            try:
                made = make_behaviours(
                    scene, agents, cls if role == "ego" else None, cls if role == "helper" else None
                )
            except Exception as exc:
                raise ConformanceError(
                    f"{_name(cls)}(name, scene, rng) raised {type(exc).__name__}: {exc}. Fix: "
                    "keep AgentBehaviour's constructor signature (name, scene, rng)"
                ) from exc
            log: list[Any] = []
            wrapped = {a: _Checked(made[a], spaces, log, max_call_s) for a in chosen}
            what = "with radio faults" if scene.radio.faults.any else "without faults"
            try:
                run_episode(
                    scene,
                    policy=None,
                    steps=None,
                    seed=seed,
                    behaviours={**made, **wrapped},
                    detector=detector,
                )
            except ConformanceError as exc:
                raise ConformanceError(f"{exc} [episode {what}]") from exc
            except Exception as exc:
                raise ConformanceError(
                    f"an episode with {_name(cls)} as the {role} ({what}) failed: "
                    f"{type(exc).__name__}: {exc}. Fix: its actions must be what the env and "
                    "the other agents expect (see the shipped behaviour of that role)"
                ) from exc
            runs.append(log)
        if len(runs) < 2:
            continue
        a, b = runs
        for (k, agent, act_a), (_, _, act_b) in zip(a, b, strict=False):
            if not _same(act_a, act_b):
                keys = [key for key in act_a if not _same(act_a[key], act_b.get(key))]
                raise ConformanceError(
                    f"{_name(cls)} is not deterministic: agent {agent} at step {k} chose "
                    f"different {keys} in two runs with the same seed. Fix: draw only from "
                    "self.rng, never from time, os.urandom, np.random.default_rng() without a "
                    "seed, or set iteration order"
                )
        if len(a) != len(b):
            raise ConformanceError(f"{_name(cls)}: two runs with one seed took different steps")


# ---- detectors -------------------------------------------------------------------------------
def _detector_images(h: int, w: int) -> list[np.ndarray]:
    """Three rendered frames with pedestrians in fog, noise, black, white."""
    from mavsim.seeding import rng_for
    from mavsim.sensors import Renderer
    from mavsim.testing.scenario import Scenario
    from mavsim.world import World

    scene = (
        Scenario(fog_mor_m=120)
        .set("camera.width_px", w)
        .set("camera.height_px", h)
        .helper(ahead_m=15, lane=1)
        .pedestrian(ahead_m=20)
        .pedestrian(ahead_m=30, side="left", offset_m=0.5)
        .pedestrian(ahead_m=45, offset_m=-1.0)
        .build()
    )
    world = World.from_scene(scene)
    renderer = Renderer(world, rng_for(0, "render"))
    frames = [renderer.render_vehicle(i, t).image for i, t in ((0, 0.0), (0, 0.5), (1, 0.2))]
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    return [*frames, noise, np.zeros((h, w, 3), np.uint8), np.full((h, w, 3), 255, np.uint8)]


def _check_detections(what: str, dets: Any, n: int, h: int, w: int, threshold: float) -> None:
    from agents.perception.detector import CLASS_NAMES, Detections

    if not isinstance(dets, list) or len(dets) != n:
        got = len(dets) if isinstance(dets, list) else type(dets).__name__
        raise ConformanceError(
            f"{what} returned {got} results for {n} images; detect must return a list with one "
            "Detections per image, in order (Detections.empty() where nothing is found)"
        )
    for i, d in enumerate(dets):
        where = f"{what}, image {i}"
        if not isinstance(d, Detections):
            raise ConformanceError(
                f"{where}: got {type(d).__name__}; return agents.perception.detector.Detections"
            )
        b, s, c = np.asarray(d.boxes_xyxy_px), np.asarray(d.scores), np.asarray(d.classes)
        k = s.shape[0] if s.ndim == 1 else -1
        if k < 0 or b.shape != (k, 4) or c.shape != (k,):
            raise ConformanceError(
                f"{where}: shapes boxes {b.shape}, scores {s.shape}, classes {c.shape}; they "
                "must be (n, 4), (n,), (n,)"
            )
        if not (np.isfinite(b).all() and np.isfinite(s).all()):
            raise ConformanceError(f"{where}: NaN or inf in boxes or scores. Fix: drop them")
        if (b[:, 2] < b[:, 0]).any() or (b[:, 3] < b[:, 1]).any():
            raise ConformanceError(
                f"{where}: a box with x2 < x1 or y2 < y1; boxes are x1, y1, x2, y2 in px"
            )
        if (b[:, [0, 2]] < -1).any() or (b[:, [0, 2]] > w + 1).any() or (b[:, [1, 3]] < -1).any():
            raise ConformanceError(
                f"{where}: a box outside the {w} x {h} px image. Fix: clip to the image"
            )
        if (b[:, [1, 3]] > h + 1).any():
            raise ConformanceError(
                f"{where}: a box outside the {w} x {h} px image. Fix: clip to the image"
            )
        if ((s < 0) | (s > 1)).any():
            raise ConformanceError(f"{where}: scores outside [0, 1]. Fix: use probabilities")
        if (s < threshold - 1e-6).any():
            raise ConformanceError(
                f"{where}: a score {float(s.min()):.3f} below the detector's score_threshold "
                f"{threshold:g}. Fix: keep only scores >= self.score_threshold"
            )
        if c.dtype.kind not in "iu" or ((c < 0) | (c >= len(CLASS_NAMES))).any():
            raise ConformanceError(
                f"{where}: classes must be integers in 0 .. {len(CLASS_NAMES) - 1} "
                f"({', '.join(CLASS_NAMES)})"
            )


def _close_detections(a: Any, b: Any, tol_px: float, tol_score: float) -> bool:
    if len(a) != len(b):
        return False
    if len(a) == 0:
        return True
    oa, ob = np.argsort(-a.scores, kind="stable"), np.argsort(-b.scores, kind="stable")
    return bool(
        np.allclose(a.boxes_xyxy_px[oa], b.boxes_xyxy_px[ob], atol=tol_px)
        and np.allclose(a.scores[oa], b.scores[ob], atol=tol_score)
    )


def check_detector(
    cls: Any,
    *,
    height_px: int = 192,
    width_px: int = 320,
    max_image_s: float = 0.5,
    tol_px: float = 1.0,
    tol_score: float = 0.02,
) -> None:
    """Check a detector; raises ``ConformanceError`` with the fix.

    Args:
        cls: a ``agents.perception.detector.Detector`` subclass (built with no arguments), or
            an instance.
        height_px, width_px: the image size (the default scene's camera).
        max_image_s: the longest a batch may take per image (after a warm-up call).
        tol_px, tol_score: how far an image's boxes and scores may move between detecting it
            alone and in a batch.
    """
    from agents.perception.detector import Detector, DetectorInputError

    det = cls
    if isinstance(cls, type):
        if not issubclass(cls, Detector):
            raise ConformanceError(
                f"{_name(cls)} is not a Detector subclass. Fix: class "
                f"{cls.__name__}(agents.perception.detector.Detector) implementing "
                "_detect(batch) -> list[Detections]"
            )
        _require_concrete(cls)
        try:
            det = cls()
        except Exception as exc:
            raise ConformanceError(
                f"{_name(cls)}() raised {type(exc).__name__}: {exc}. Fix: scenes build "
                "detectors with no arguments; give every parameter a default"
            ) from exc
    elif not isinstance(cls, Detector):
        raise ConformanceError(f"{type(cls).__qualname__} is not a Detector (subclass Detector)")
    name = _name(type(det))
    h, w = height_px, width_px
    images = _detector_images(h, w)
    batch = np.stack(images)
    threshold = float(getattr(det, "score_threshold", 0.0))
    blur = [0.0, 3.0, float("nan"), 1.0, 0.0, 0.0] if det.uses_blur else None
    kw = {"blur_px": blur} if blur is not None else {}
    _call(f"{name}.detect (warm-up)", det.detect, batch[:1])
    copy = batch.copy()
    t0 = time.perf_counter()
    out = _call(f"{name}.detect on a batch of {len(images)}", det.detect, batch, **kw)
    per_image = (time.perf_counter() - t0) / len(images)
    if not np.array_equal(batch, copy):
        raise ConformanceError(
            f"{name}.detect changed its input images in place. Fix: work on a copy"
        )
    _check_detections(f"{name}.detect on a batch", out, len(images), h, w, threshold)
    if per_image > max_image_s:
        raise ConformanceError(
            f"{name}.detect took {per_image:.3f} s per image (allowed {max_image_s:g} s): "
            "every agent's images of a step go through one call. Fix: batch the work, or "
            "raise max_image_s on a slow machine"
        )
    again = _call(f"{name}.detect on the same images as a list", det.detect, list(batch), **kw)
    _check_detections(f"{name}.detect on a list", again, len(images), h, w, threshold)
    for i, (a, b) in enumerate(zip(out, again, strict=True)):
        if not _close_detections(a, b, 1e-6, 1e-6):
            raise ConformanceError(
                f"{name}.detect is not repeatable: image {i} gave other boxes the second time. "
                "Fix: no randomness at inference (eval mode, no dropout, seeded generators)"
            )
    for i in (0, 3):
        one_kw = {"blur_px": blur[i]} if blur is not None else {}
        alone = _call(f"{name}.detect on one image", det.detect, images[i], **one_kw)
        _check_detections(f"{name}.detect on one (H, W, 3) image", alone, 1, h, w, threshold)
        if not _close_detections(alone[0], out[i], tol_px, tol_score):
            raise ConformanceError(
                f"{name}.detect gives image {i} other boxes alone ({len(alone[0])}) than in a "
                f"batch ({len(out[i])}): an image's detections must not depend on the others "
                "in its batch. Fix: no batch-wide normalisation or thresholds"
            )
    empty = _call(f"{name}.detect on an empty list", det.detect, [])
    if empty != []:
        raise ConformanceError(f"{name}.detect([]) returned {empty!r}; it must return []")
    small = _call(f"{name}.detect on a 64 x 96 image", _detect_or_refuse, det, images[0][:64, :96])
    if small is not None:
        _check_detections(f"{name}.detect on a 64 x 96 image", small, 1, 64, 96, threshold)
    for bad, why in (
        (batch.astype(np.float32), "float32 images"),
        (batch[..., :2], "two-channel images"),
    ):
        try:
            det.detect(bad)
        except DetectorInputError:
            continue
        except Exception as exc:
            raise ConformanceError(
                f"{name}.detect on {why} raised {type(exc).__name__}; bad input must raise "
                "DetectorInputError with the reason. Fix: keep Detector.detect (it validates) "
                "and implement _detect"
            ) from exc
        raise ConformanceError(
            f"{name}.detect accepted {why}; it must raise DetectorInputError. Fix: keep "
            "Detector.detect (it validates with as_batch) and implement _detect"
        )


def _detect_or_refuse(det: Any, image: np.ndarray) -> Any:
    """A detector may refuse an image size with DetectorInputError (None), not crash."""
    from agents.perception.detector import DetectorInputError

    try:
        return det.detect(image)
    except DetectorInputError:
        return None


def _warm_up(fn: Callable[..., Any], instances: list[tuple[str, Any]], seed: int) -> None:
    """One untimed call per objective first (compiled kernels, caches); errors come later."""
    seen: set[str] = set()
    for _label, problem in instances:
        if problem.objective in seen:
            continue
        seen.add(problem.objective)
        args = {"rng": np.random.default_rng(seed)} if _takes_rng(fn) else {}
        try:
            fn(problem, **args)
        except Exception:
            pass  # the checked call reports it


# ---- selection solvers -----------------------------------------------------------------------
def _selection_instances(seed: int) -> list[tuple[str, Any]]:
    from agents.selection.instances import random_instance
    from agents.selection.problem import SelectionProblem

    rng = np.random.default_rng(seed)
    out: list[tuple[str, Any]] = []
    for objective in ("paper", "normalized", "coverage"):
        for n, m in ((6, 2), (9, 3)):
            p = random_instance(rng, n, m, objective=objective)
            out.append((f"random {objective} N={n} M={m}", p))
    base = random_instance(rng, 5, 2, objective="normalized")
    t1 = base.x0.shape[0]
    out += [
        ("one helper, M=1", random_instance(rng, 1, 1, objective="normalized")),
        ("M = N", random_instance(rng, 4, 4, objective="normalized")),
        ("M > N", base.with_(M=7)),
        ("exactly M", base.with_(cardinality="exactly")),
        ("with delivery probabilities", random_instance(rng, 6, 2, delivery=True)),
        ("standing helpers (v = 0)", base.with_(v=np.zeros(5), x=base.x[:, :1].repeat(t1, 1))),
        ("zero visual ranges", base.with_(R=np.zeros_like(base.R), R_eff=np.zeros_like(base.R))),
        (
            "identical helpers (ties)",
            SelectionProblem.create(
                x=np.tile(base.x[:1], (4, 1)),
                x0=base.x0,
                R=np.tile(base.R[:1], (4, 1)),
                v=np.full(4, base.v[0]),
                camera=base.camera,
                M=2,
                objective="normalized",
            ),
        ),
    ]
    return out


def _as_mask(result: Any, n: int) -> np.ndarray | None:
    if hasattr(result, "mask"):
        return np.asarray(result.mask)
    arr = np.asarray(result)
    if arr.dtype == bool:
        return arr
    if arr.ndim == 1 and arr.dtype.kind in "iu":
        if (arr < 0).any() or (arr >= n).any() or len(set(arr.tolist())) != arr.size:
            return None
        mask = np.zeros(n, bool)
        mask[arr] = True
        return mask
    return None


def _timed_call(fn: Any, problem: Any, seed: int, what: str, max_call_s: float, fix: str) -> Any:
    """``fn(problem)`` (with a fresh seeded ``rng`` where it takes one), checked for global RNG
    use and for ``max_call_s``; ``fix`` says what to do when it is too slow."""
    args = {"rng": np.random.default_rng(seed)} if _takes_rng(fn) else {}
    t0 = time.perf_counter()
    with _no_global_rng(what):
        out = fn(problem, **args)
    took = time.perf_counter() - t0
    if took > max_call_s:
        raise ConformanceError(f"{what} took {took:.2f} s (allowed {max_call_s:g} s). Fix: {fix}")
    return out


def check_selection_solver(
    fn: Callable[..., Any], *, seed: int = 0, max_call_s: float = 2.0, repeat: bool = True
) -> None:
    """Check ``fn(problem, rng=rng)`` (a ``SelectionProblem`` in; a ``SelectionResult``, a
    boolean mask or helper indices out) on random and edge-case instances.

    A solver may refuse an instance with ``SelectionError`` (e.g. an objective it does not
    handle) but must solve at least one objective's instances. Checked: feasible selections
    (``problem.is_feasible``); a result's ``mask`` equal to ``selected`` and its ``objective``
    equal to ``agents.selection.solve.evaluate``; never better than the certified optimum
    (``exact``); the same selection for the same seed; no global RNG; ``max_call_s``.
    """
    from agents.selection.problem import SelectionError
    from agents.selection.solve import evaluate, solve

    name = _name(fn)
    solved = 0
    instances = _selection_instances(seed)
    _warm_up(fn, instances, seed)
    for label, problem in instances:
        what = f"{name} on {label}"

        def run(p: Any = problem, what: str = what) -> Any:
            return _timed_call(
                fn,
                p,
                seed,
                what,
                max_call_s,
                "bound the search (the ego decides within a step), or raise max_call_s",
            )

        try:
            result = run()
        except SelectionError:
            continue
        except ConformanceError:
            raise
        except Exception as exc:
            raise ConformanceError(
                f"{what} raised {type(exc).__name__}: {exc}. Fix: solve it, or refuse with "
                "agents.selection.problem.SelectionError and a one-line reason"
            ) from exc
        solved += 1
        mask = _as_mask(result, problem.n)
        if mask is None or mask.shape != (problem.n,):
            raise ConformanceError(
                f"{what} returned {_short(result) if mask is None else mask.shape}; return a "
                f"SelectionResult, a boolean mask of shape ({problem.n},) or distinct helper "
                "indices in 0 .. N - 1"
            )
        if not problem.is_feasible(mask):
            raise ConformanceError(
                f"{what} selected {int(mask.sum())} helpers; allowed sizes "
                f"{list(problem.sizes())} ({problem.cardinality} M = {problem.M}, N = "
                f"{problem.n}). Fix: respect problem.sizes()"
            )
        value = evaluate(problem, mask)
        if hasattr(result, "selected"):
            if tuple(result.selected) != tuple(int(i) for i in np.flatnonzero(mask)):
                raise ConformanceError(
                    f"{what}: result.selected {tuple(result.selected)} disagrees with its mask "
                    f"{np.flatnonzero(mask).tolist()}; selected is the ascending indices of mask"
                )
            rep = float(result.objective)
            if not (math.isclose(rep, value, rel_tol=1e-6, abs_tol=1e-9) or rep == value):
                raise ConformanceError(
                    f"{what}: reports objective {rep!r} but its selection's objective is "
                    f"{value!r}. Fix: report agents.selection.solve.evaluate(problem, mask)"
                )
        if problem.n <= 10:
            best = solve(problem, "exact")
            better = (
                value < best.objective - 1e-9
                if best.sense == "min"
                else (value > best.objective + 1e-9)
            )
            if better and math.isfinite(best.objective):
                raise ConformanceError(
                    f"{what}: objective {value!r} beats the certified optimum "
                    f"{best.objective!r}: the selection is evaluated wrongly"
                )
        if repeat:
            mask2 = _as_mask(run(), problem.n)
            if mask2 is None or not np.array_equal(mask, mask2):
                raise ConformanceError(
                    f"{name} is not deterministic: {label} gave two selections with the same "
                    "seed. Fix: draw only from the rng argument, break ties by index"
                )
    if solved == 0:
        raise ConformanceError(
            f"{name} refused every instance with SelectionError; it must solve at least the "
            "instances of one objective (paper, normalized or coverage)"
        )


# ---- allocation solvers ----------------------------------------------------------------------
def _allocation_instances(seed: int) -> list[tuple[str, Any]]:
    from agents.allocation import AllocationProblem
    from transport.units import dbm_to_mw

    rng = np.random.default_rng(seed)
    out: list[tuple[str, Any]] = []
    for objective in ("sum", "ee"):
        for m in (1, 3, 5):
            out.append(
                (
                    f"random {objective} M={m}",
                    AllocationProblem.create(
                        distances_m=rng.uniform(10.0, 400.0, m),
                        P_T_mw=float(rng.uniform(m * 1.0, m * 200.0)),
                        w_T=int(rng.integers(m + 1, m + 40)),
                        objective=objective,
                        shadowing_db=rng.normal(0.0, 3.0, m),
                    ),
                )
            )
    tight_p = float(3 * dbm_to_mw(0.0))
    out += [
        ("w_T = M * w_min", AllocationProblem.create([50.0, 120.0, 300.0], 300.0, 3)),
        ("P_T = sum of p_min", AllocationProblem.create([50.0, 120.0, 300.0], tight_p, 20)),
        (
            "p_min = p_max",
            AllocationProblem.create([50.0, 120.0], 400.0, 10, p_min_dbm=20.0, p_max_dbm=20.0),
        ),
        ("a helper at 0 m", AllocationProblem.create([0.0, 80.0], 200.0, 10)),
        ("an unreachable helper (5 km)", AllocationProblem.create([40.0, 5000.0], 200.0, 10)),
        ("w_min = 0", AllocationProblem.create([30.0, 90.0, 150.0], 200.0, 10, w_min=0)),
    ]
    return out


def check_allocation_solver(
    fn: Callable[..., Any], *, seed: int = 0, max_call_s: float = 2.0, repeat: bool = True
) -> None:
    """Check ``fn(problem, rng=rng)`` (an ``AllocationProblem`` in, an ``AllocationResult``
    out) on random and edge-case instances: every constraint met exactly
    (``problem.violation``), power_dbm equal to power_mw in dBm, the objective, throughput and
    energy as ``problem.evaluate`` gives them, the same result for the same seed, no global
    RNG, ``max_call_s``."""
    from agents.allocation.problem import AllocationError
    from transport.units import mw_to_dbm

    name = _name(fn)
    instances = _allocation_instances(seed)
    _warm_up(fn, instances, seed)
    for label, problem in instances:
        what = f"{name} on {label}"

        def run(p: Any = problem, what: str = what) -> Any:
            return _timed_call(
                fn, p, seed, what, max_call_s, "fewer iterations or starts, or raise max_call_s"
            )

        try:
            result = run()
        except ConformanceError:
            raise
        except Exception as exc:
            kind = "AllocationError" if isinstance(exc, AllocationError) else type(exc).__name__
            raise ConformanceError(
                f"{what} raised {kind}: {exc}. Every instance here is feasible (create "
                "validated it): the solver must return an allocation"
            ) from exc
        for attr in ("rbs", "power_mw", "power_dbm", "objective"):
            if not hasattr(result, attr):
                raise ConformanceError(
                    f"{what} returned {type(result).__name__} without {attr!r}; return an "
                    "agents.allocation.solve.AllocationResult"
                )
        rbs, power = np.asarray(result.rbs), np.asarray(result.power_mw, np.float64)
        bad = problem.violation(rbs, power)
        if bad is not None:
            raise ConformanceError(
                f"{what} breaks a constraint: {bad}. Fix: round blocks by largest remainder "
                "(agents.allocation.solvers.largest_remainder) and clip powers "
                "(feasible_power); check with problem.violation(rbs, power_mw)"
            )
        if not np.allclose(np.asarray(result.power_dbm), mw_to_dbm(power), atol=1e-9):
            raise ConformanceError(
                f"{what}: power_dbm is not power_mw in dBm. Fix: "
                "power_dbm = transport.units.mw_to_dbm(power_mw)"
            )
        ev = problem.evaluate(rbs, power)
        rep = float(result.objective)
        if not (
            math.isclose(rep, ev.objective, rel_tol=1e-6, abs_tol=1e-12) or rep == ev.objective
        ):
            raise ConformanceError(
                f"{what}: reports objective {rep!r}, its allocation's is {ev.objective!r}. "
                "Fix: report problem.evaluate(rbs, power_mw).objective"
            )
        if repeat:
            again = run()
            same = np.array_equal(np.asarray(again.rbs), rbs) and np.allclose(
                np.asarray(again.power_mw, np.float64), power, rtol=1e-12, atol=0.0
            )
            if not same:
                raise ConformanceError(
                    f"{name} is not deterministic: {label} gave two allocations with the same "
                    "seed. Fix: draw only from the rng argument"
                )
