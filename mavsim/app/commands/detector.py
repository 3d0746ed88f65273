"""``mavsim train-detector``, ``mavsim eval-detector`` and ``mavsim bench detector``."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from mavsim.errors import UserError

if TYPE_CHECKING:
    import numpy as np

# agents (and torch) are imported inside the commands: `mavsim scene ...` stays fast.
# The default weights path, kept in step with agents.perception.centernet.WEIGHTS_PATH:
WEIGHTS_PATH = (
    Path(__file__).resolve().parents[3] / "agents" / "perception" / "weights" / "tiny_centernet.pt"
)
# each preset's weights (agents.perception.centernet.WEIGHTS_PATH, FAST_WEIGHTS_PATH) and
# presets (agents.perception.train.PRESETS), kept in step (tests/test_detector.py checks):
PRESET_WEIGHTS = {
    "accurate": WEIGHTS_PATH,
    "fast": WEIGHTS_PATH.with_name("tiny_centernet_fast.pt"),
}
PRESET_HELP = (
    "accurate (the default detector: the dense network and its box refiner) or fast (a network "
    "a quarter the size without the refiner: 3-4x the frames/s, lower AP); names the weights."
)
# a setting to evaluate that trains nothing of its own: the fast preset's dense network with
# the accurate preset's box refiner (agents.perception.centernet.TinyCenterNetBalancedDetector)
BALANCED = "balanced"
EVAL_PRESET_HELP = (
    "accurate (the default detector: the dense network and its box refiner), fast (a network a "
    "quarter the size without the refiner: 3-4x the frames/s, lower AP) or balanced (the fast "
    "network with the accurate preset's box refiner: about 1.5x the default's frames/s); names "
    "the weights."
)

# held-out evaluation: 160 scenes never used to train, tune or pick weights (training draws
# seeds from 1 000 000; seeds 0-11 were the evaluation set and 100-159 validation until the
# ONNX Runtime issue, and were looked at many times): a 95 % interval of AP within 60 m
# +-0.019 wide in clear weather, where 60 scenes gave +-0.027 and 12 +-0.05 (docs/DETECTOR.md)
DEFAULT_EVAL_SEEDS = "10000-10159"
# kept in step with agents.perception.train.RefinerConfig.time_budget_s and
# agents.perception.centernet.OPERATING_THRESHOLD (tests/test_detector.py checks):
REFINER_BUDGET_S = 2700.0
OPERATING_THRESHOLD = 0.5
# the ONNX Runtime issue's floors (batch 11, 320 x 192, 2 cores, a quiet machine): the default
# at least 200 frames/s and twice its torch speed in the same run, the fast preset 600 frames/s
FLOORS = {
    "default": {"frames_per_s": 200.0, "speedup_vs_torch": 2.0},
    "fast": {"frames_per_s": 600.0},
}
BACKEND_HELP = (
    "onnx (default: ONNX Runtime, float32) or torch (eager torch, in --precision); the same "
    "boxes to float rounding."
)


def parse_seeds(text: str) -> list[int]:
    """``"0-9"`` or ``"1,5,7"`` or ``"0-4,10"`` -> sorted unique seeds."""
    seeds: set[int] = set()
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                a, b = (int(v) for v in part.split("-", 1))
                if b < a or b - a > 100_000:
                    raise ValueError
                seeds.update(range(a, b + 1))
            elif part:
                seeds.add(int(part))
    except ValueError:
        raise UserError(
            f"--seeds {text!r}: expected e.g. 0-9 or 1,5,7 (non-negative integers)"
        ) from None
    if not seeds or min(seeds) < 0:
        raise UserError(f"--seeds {text!r}: give at least one non-negative seed")
    return sorted(seeds)


PRECISION_HELP = (
    "auto (default: bf16 where the CPU runs it natively, else fp32), fp32, bf16 (torch "
    "backend: bfloat16 autocast, 2-3x faster on CPUs with AMX or AVX-512 BF16, boxes differ "
    "slightly) or int8 (onnx backend: static quantisation calibrated on training scenes, "
    "agents/perception/quantize.py)."
)


def _preset(preset: str) -> str:
    if preset == BALANCED:
        raise UserError(
            f"--preset {BALANCED}: nothing of its own to train (the fast preset's network with "
            "the accurate preset's box refiner); train --preset fast and --preset accurate"
        )
    if preset not in PRESET_WEIGHTS:
        raise UserError(f"--preset {preset!r}: expected one of {', '.join(PRESET_WEIGHTS)}")
    return preset


def _weights(weights: Path | None, preset: str) -> Path:
    """``--weights`` where given, else the preset's shipped weights."""
    return weights if weights is not None else PRESET_WEIGHTS[_preset(preset)]


def _detector(
    weights: Path,
    threshold: float,
    precision: str = "auto",
    refiner_weights: Path | None = None,
    backend: str = "onnx",
):
    from agents.perception import TinyCenterNetDetector

    if precision not in ("auto", "fp32", "bf16", "int8"):
        raise UserError(f"--precision {precision!r}: expected auto, fp32, bf16 or int8")
    if backend not in ("onnx", "torch"):
        raise UserError(f"--backend {backend!r}: expected onnx or torch")
    if backend == "onnx" and precision == "bf16":
        raise UserError(
            "--precision bf16: needs --backend torch (the onnx backend runs fp32 or int8)"
        )
    if backend == "torch" and precision == "int8":
        raise UserError("--precision int8: needs --backend onnx (torch runs fp32 or bf16)")
    try:
        return TinyCenterNetDetector(
            weights,
            score_threshold=threshold,
            precision=precision,
            refiner_weights=refiner_weights,
            backend=backend,
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None


def train_detector_command(
    out: Annotated[
        Path | None,
        typer.Option(
            help="Weights file to write (default: the preset's shipped file; the model card, "
            "MODEL_CARD.md or MODEL_CARD_FAST.md, goes next to it)."
        ),
    ] = None,
    preset: Annotated[str, typer.Option(help=PRESET_HELP)] = "accurate",
    seed: Annotated[int, typer.Option(min=0, help="Training seed.")] = 0,
    steps: Annotated[
        int | None,
        typer.Option(
            min=1,
            max=1_000_000,
            help="Optimiser steps (default: the preset's: accurate 5500, or 2000 where the "
            "CPU trains in float32; fast 3000).",
        ),
    ] = None,
    time_budget_s: Annotated[
        float,
        typer.Option(
            min=1.0, help="Stop the dense network's training after this many s (weights differ)."
        ),
    ] = 1800.0,
    refiner_budget_s: Annotated[
        float,
        typer.Option(
            min=1.0, help="Stop the box refiner's stage (data and training) after this many s."
        ),
    ] = REFINER_BUDGET_S,
    eval_seeds: Annotated[
        str, typer.Option(help="Held-out seeds for the model card.")
    ] = DEFAULT_EVAL_SEEDS,
    views: Annotated[int, typer.Option(min=1, max=200, help="Views per evaluation scene.")] = 10,
    threads: Annotated[
        int | None,
        typer.Option(
            min=1,
            max=64,
            help="Torch threads (default: min(2, cores)); the weights are bit-identical only "
            "for the same seed and thread count.",
        ),
    ] = None,
    fp32: Annotated[
        bool,
        typer.Option(
            "--fp32",
            help="Train in float32 (default: bfloat16 autocast where the CPU has AMX or "
            "AVX-512 BF16, about 1.7x faster; float32 elsewhere).",
        ),
    ] = False,
    slim_steps: Annotated[
        int | None,
        typer.Option(
            min=0,
            max=1_000_000,
            help="Steps of the slimming stage's distilled fine-tune (accurate preset; default "
            "2000, about 18 min on 2 cores in float32; 0: no slimming, the full network).",
        ),
    ] = None,
    refiner_only: Annotated[
        bool,
        typer.Option(
            "--refiner-only",
            help="Keep the dense network in --out and (re)train only its box refiner "
            "(accurate preset).",
        ),
    ] = False,
) -> None:
    """Train the built-in detector from scratch on mavsim renders; evaluate; write the card.

    Stages: the dense network (until --steps or --time-budget-s); then (accurate preset) its
    slimming, a fine-tune of the narrower network distilled from the full one (float32); and
    the box refiner on the dense network's detections (float32, until its steps or
    --refiner-budget-s).
    """
    from agents.perception.card import card_path, eval_table, write_model_card
    from agents.perception.centernet import WeightsError, load_model, save_model
    from agents.perception.evaluate import evaluate_detector
    from agents.perception.train import (
        PRESET_REFINER,
        RefinerConfig,
        planned_steps,
        preset_config,
        train,
        train_refiner,
        train_slim,
    )

    preset = _preset(preset)
    out = _weights(out, preset)
    refined = PRESET_REFINER[preset]
    if refiner_only and not refined:
        raise UserError(f"--refiner-only: the {preset} preset has no box refiner")
    n_threads = threads or max(1, min(2, os.cpu_count() or 1))
    ref_cfg = RefinerConfig(seed=seed, threads=n_threads, time_budget_s=refiner_budget_s)
    cfg = preset_config(
        preset,
        seed=seed,
        time_budget_s=time_budget_s,
        threads=n_threads,
        bf16=not fp32,
        # --steps holds in either precision (the preset's own count differs in float32)
        **({} if steps is None else {"steps": steps, "fp32_steps": None}),
        **({} if slim_steps is None else {"slim_steps": slim_steps}),
    )
    if slim_steps == 0:
        cfg = dataclasses.replace(cfg, slim_inner=None)
    if slim_steps and cfg.slim_inner is None:
        raise UserError(f"--slim-steps: the {preset} preset is not slimmed (use 0 or leave it out)")
    con = Console(stderr=True)
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("loss {task.fields[loss]:.3f}"),
        TimeRemainingColumn(),
    )
    if refiner_only:
        try:
            model = load_model(out)
        except WeightsError as exc:
            raise UserError(f"--refiner-only: {exc}") from None
        old = out.with_name(out.stem + "_eval.json")
        try:
            info = json.loads(old.read_text())["train"]
            info.pop("refiner", None)
            if isinstance(info.get("slim"), dict):  # the refiner trained now reads its network
                info["slim"].pop("refiner_on_full_network", None)
        except (OSError, ValueError, KeyError, TypeError):
            raise UserError(
                f"--refiner-only: {old} (the dense network's training record) is missing or "
                "unreadable; train both stages instead"
            ) from None
    else:
        model, info = _with_progress(
            con, columns, "dense network", planned_steps(cfg), lambda shown: train(cfg, shown)
        )
        note = budget_note(
            info["steps_done"], info["steps_planned"], info["train_s"], time_budget_s
        )
        if note:
            con.print(note, style="yellow", highlight=False, soft_wrap=True)
        if cfg.slim_inner is not None:
            model, slim_info = _with_progress(
                con,
                columns,
                "slimming",
                cfg.slim_steps,
                lambda shown: train_slim(cfg, model, shown),
            )
            info = {**info, "slim": slim_info}
    refiner = None
    if refined:
        refiner, ref_info = _with_progress(
            con,
            columns,
            "box refiner",
            ref_cfg.steps,
            lambda shown: train_refiner(model, ref_cfg, shown),
        )
        info = {**info, "refiner": ref_info}
    save_model(model, out, refiner)
    # the ONNX Runtime graphs of these weights, into the cache keyed by their checksum
    # (agents/perception/onnx_backend.py); the card below evaluates the default backend
    detector = _detector(
        out, OPERATING_THRESHOLD, "fp32"
    )  # the card's reference numbers: fp32 everywhere
    report = evaluate_detector(detector, parse_seeds(eval_seeds), views)
    write_model_card(
        out,
        info,
        report,
        parse_seeds(eval_seeds),
        views,
        detector.score_threshold,
        detector.precision,
        detector.refine_passes,
        detector.backend,
    )
    con.print(eval_table(report))
    ref = info.get("refiner")
    typer.echo(
        f"wrote {out}, {card_path(out, preset)} ({info['steps_done']} steps, {info['train_s']} s"
        + (
            f"; slimming {sl['steps_done']} steps, {sl['train_s']} s"
            if (sl := info.get("slim"))
            else ""
        )
        + (f"; refiner {ref['steps_done']} steps, {ref['train_s']} s)" if ref else ")")
    )


def _with_progress(con, columns, label: str, total: int, run):
    """``run(on_step)`` with a progress bar ``label`` of ``total`` steps showing the loss."""
    with Progress(*columns, console=con) as progress:
        task = progress.add_task(label, total=total, loss=float("nan"))
        return run(lambda step, parts: progress.update(task, completed=step, loss=parts["loss"]))


def budget_note(steps_done: int, steps: int, train_s: float, budget_s: float) -> str | None:
    """A one-line note when the time budget cut the dense network's schedule short, else None.

    The learning rate follows a cosine over all ``steps``, so a cut run stops before it has
    annealed, and where it stops depends on the machine's speed at the time: its weights are
    not reproducible run to run. ``--steps`` sized to the budget gives the whole schedule and
    the same weights every run, and better ones: in fp32 on 2 cores, AP50 within 60 m 0.730 cut
    at 2129 of 5500 steps, 0.814 over a whole 2100 (docs/DETECTOR.md).
    """
    if steps_done >= steps:
        return None
    from agents.perception.train import cosine_share

    lr_share = cosine_share(steps_done, steps)
    fit = max(100, int(steps_done * budget_s / max(train_s, 1e-9)) // 100 * 100)
    return (
        f"note: the {budget_s:.0f} s budget stopped the dense network at {steps_done} of {steps} "
        f"steps, its learning rate still at {lr_share:.2f} of its peak (where it stops depends "
        f"on this machine's speed, so these weights are not reproducible); --steps {fit} fits "
        "the budget here and gives the whole schedule, the same weights every run"
    )


def eval_detector_command(
    seeds: Annotated[
        str, typer.Option(help="Held-out scene seeds, e.g. 0-11.")
    ] = DEFAULT_EVAL_SEEDS,
    views: Annotated[int, typer.Option(min=1, max=200, help="Views per scene.")] = 10,
    preset: Annotated[str, typer.Option(help=EVAL_PRESET_HELP)] = "accurate",
    weights: Annotated[
        Path | None,
        typer.Option(help="Weights file (default: the preset's; balanced: the fast preset's)."),
    ] = None,
    threshold: Annotated[
        float, typer.Option(min=0.0, max=1.0, help="Operating score threshold.")
    ] = OPERATING_THRESHOLD,
    precision: Annotated[str, typer.Option(help=PRECISION_HELP)] = "auto",
    backend: Annotated[str, typer.Option(help=BACKEND_HELP)] = "onnx",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """AP@0.5, precision, recall, F1 and mean IoU by fog and distance on held-out seeds (95 %
    scene-bootstrap intervals of AP and their half-widths in the JSON)."""
    from agents.perception.card import eval_table
    from agents.perception.evaluate import evaluate_detector

    if preset not in (*PRESET_WEIGHTS, BALANCED):
        raise UserError(
            f"--preset {preset!r}: expected one of {', '.join((*PRESET_WEIGHTS, BALANCED))}"
        )
    if preset == BALANCED:
        det = _detector(
            _weights(weights, "fast"),
            threshold,
            precision,
            refiner_weights=WEIGHTS_PATH,
            backend=backend,
        )
    else:
        det = _detector(_weights(weights, preset), threshold, precision, backend=backend)
    report = evaluate_detector(det, parse_seeds(seeds), views)
    if as_json:
        print(json.dumps(report))
    else:
        Console().print(eval_table(report))


def _unsplit(weights: Path):
    """The fp32 torch detector with the batch in one call (intra-op threads only), for
    comparison."""
    det = _detector(weights, OPERATING_THRESHOLD, "fp32", backend="torch")
    det.split_batch = False
    return det


def _without_refiner(weights: Path):
    """The default-backend detector without its box refiner (the dense boxes), for comparison."""
    det = _detector(weights, OPERATING_THRESHOLD, "fp32")
    det.refiner = None
    return det


def _one_pass(weights: Path, refiner_weights: Path | None = None, precision: str = "fp32"):
    """The default-backend detector with one box-refiner pass instead of two, for comparison."""
    det = _detector(weights, OPERATING_THRESHOLD, precision, refiner_weights=refiner_weights)
    det.refine_passes = 1
    return det


def _timings(
    det, imgs: np.ndarray, blur_px: np.ndarray, repeats: int, singles: int | None = None
) -> tuple[list, list]:
    """``repeats`` batch times and ``singles`` (default ``max(10, repeats)``) single-image
    times (s)."""
    batch = imgs.shape[0]
    per_batch, lat = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        det.detect(imgs, blur_px=blur_px)
        per_batch.append(time.perf_counter() - t)
    for k in range(max(10, repeats) if singles is None else singles):
        t = time.perf_counter()
        det.detect(imgs[k % batch], blur_px=blur_px[k % batch])
        lat.append(time.perf_counter() - t)
    return per_batch, lat


def _summary(batch: int, per_batch: list, lat: list) -> dict:
    import numpy as np

    return {
        "frames_per_s": round(batch / float(np.median(per_batch)), 1),
        "frames_per_s_best": round(batch / float(np.min(per_batch)), 1),
        "latency_ms_p50": round(1e3 * float(np.percentile(lat, 50)), 2),
        "latency_ms_p99": round(1e3 * float(np.percentile(lat, 99)), 2),
    }


def _time_detector(det, imgs: np.ndarray, blur_px: np.ndarray, repeats: int) -> dict:
    """Median batched frames/s (one descheduled burst does not move it), best batch, and the
    single-image latency percentiles; each frame with its camera's blur, as in an episode."""
    for _ in range(3):
        det.detect(imgs, blur_px=blur_px)
    return _summary(imgs.shape[0], *_timings(det, imgs, blur_px, repeats))


ROUNDS = 4  # interleaved rounds of the two backends: the same load for both


def _time_backends(dets: dict, imgs: np.ndarray, blur_px: np.ndarray, repeats: int) -> dict:
    """``_time_detector`` for each backend's detector of one setting, in ``ROUNDS`` interleaved
    rounds (a loaded machine slows both alike); name -> summary."""
    times = {name: ([], []) for name in dets}
    for det in dets.values():
        for _ in range(3):
            det.detect(imgs, blur_px=blur_px)
    per_round = max(1, -(-repeats // ROUNDS))
    singles = -(-max(10, repeats) // ROUNDS)
    for _ in range(ROUNDS):
        for name, det in dets.items():
            b, lat = _timings(det, imgs, blur_px, per_round, singles)
            times[name][0].extend(b)
            times[name][1].extend(lat)
    return {name: _summary(imgs.shape[0], *t) for name, t in times.items()}


def _setting(weights: Path, imgs, blur, repeats: int, refiner_weights: Path | None = None) -> dict:
    """One setting on both backends (interleaved): the onnx block with a ``torch`` block (fp32)
    and ``speedup_vs_torch`` (median batch against median batch)."""
    dets = {
        backend: _detector(
            weights, OPERATING_THRESHOLD, "fp32", refiner_weights=refiner_weights, backend=backend
        )
        for backend in ("onnx", "torch")
    }
    t = _time_backends(dets, imgs, blur, repeats)
    return {
        **t["onnx"],
        "backend": "onnx",
        "torch": {**t["torch"], "precision": "fp32"},
        "speedup_vs_torch": round(t["onnx"]["frames_per_s"] / t["torch"]["frames_per_s"], 2),
    }


NETWORK_WINDOWS = 169  # refiner windows timed per call: the bench batch's first pass


def _network_ratios(dets: dict, imgs: np.ndarray, repeats: int) -> dict:
    """The two networks alone, without the work between them, one thread each, ONNX Runtime
    against torch (fp32, BatchNorm folded, channels-last) on the same inputs, interleaved:
    ms per frame of the dense network (the bench batch) and per refiner window (a call of
    ``NETWORK_WINDOWS``), and torch's time over ONNX Runtime's. What bounds the whole
    detector's ``speedup_vs_torch``, where the networks are most of the time."""
    import numpy as np
    import torch

    from agents.perception import glue
    from agents.perception.layers import one_intra_op_thread
    from agents.perception.refine import CROP_COLS, CROP_ROWS

    onnx, eager = dets["onnx"], dets["torch"]
    x = glue.to_input(imgs)
    xt = torch.from_numpy(x).contiguous(memory_format=torch.channels_last)
    rng = np.random.default_rng(0)
    crops = rng.random((NETWORK_WINDOWS, 3, CROP_ROWS, CROP_COLS), dtype=np.float32)
    feats = rng.random(NETWORK_WINDOWS, dtype=np.float32)
    ct = torch.from_numpy(crops).contiguous(memory_format=torch.channels_last)
    ft = torch.from_numpy(feats)
    runs = {
        ("dense", "onnx"): lambda: onnx._ort_dense(x),
        ("dense", "torch"): lambda: eager.model(xt),
    }
    if onnx._ort_refiner is not None and eager.refiner is not None:
        runs[("refiner", "onnx")] = lambda: onnx._ort_refiner(crops, feats)
        runs[("refiner", "torch")] = lambda: eager.refiner(ct, ft)
    times: dict = {key: [] for key in runs}
    per_round = max(3, -(-repeats // ROUNDS))
    with torch.inference_mode(), one_intra_op_thread():
        for fn in runs.values():
            fn()
        for _ in range(ROUNDS):
            for key, fn in runs.items():
                for _ in range(per_round):
                    t = time.perf_counter()
                    fn()
                    times[key].append(time.perf_counter() - t)
    out: dict = {}
    for net, unit, n in (("dense", "frame", imgs.shape[0]), ("refiner", "window", NETWORK_WINDOWS)):
        if (net, "onnx") not in times:
            continue
        ms = {b: 1e3 * float(np.median(times[(net, b)])) / n for b in ("onnx", "torch")}
        out[net] = {
            f"onnx_ms_per_{unit}": round(ms["onnx"], 4),
            f"torch_ms_per_{unit}": round(ms["torch"], 4),
            "speedup_vs_torch": round(ms["torch"] / ms["onnx"], 2),
        }
    return out


def _int8_setting(weights: Path, imgs, blur, repeats: int) -> dict:
    """The default's networks in int8 (``agents/perception/quantize.py``) against the same in
    fp32 on ONNX Runtime, interleaved: the int8 block with an ``fp32`` block and
    ``speedup_vs_fp32``."""
    dets = {p: _detector(weights, OPERATING_THRESHOLD, p, backend="onnx") for p in ("int8", "fp32")}
    t = _time_backends(dets, imgs, blur, repeats)
    return {
        **t["int8"],
        "backend": "onnx",
        "fp32": t["fp32"],
        "speedup_vs_fp32": round(t["int8"]["frames_per_s"] / t["fp32"]["frames_per_s"], 2),
    }


def bench_detector_command(
    batch: Annotated[int, typer.Option(min=1, max=256, help="Batch size.")] = 11,
    repeats: Annotated[
        int, typer.Option(min=1, max=10_000, help="Timed batches (frames/s from the median).")
    ] = 100,
    weights: Annotated[Path, typer.Option(help="Weights file.")] = WEIGHTS_PATH,
    fast_weights: Annotated[
        Path,
        typer.Option(help="Weights file of the other settings' network (fast and balanced)."),
    ] = PRESET_WEIGHTS["fast"],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    int8: Annotated[
        bool,
        typer.Option(
            "--int8",
            help="Also time the default's int8 networks against fp32 (the first run on a "
            "machine calibrates and caches them, about 25 s).",
        ),
    ] = False,
) -> None:
    """Batched CPU throughput at 320 x 192 and single-image latency, threads = cores available,
    for the default, fast and balanced settings on both backends (ONNX Runtime, the default,
    and torch, fp32, interleaved in the same run: ``speedup_vs_torch``); for comparison the
    default with one refiner pass and without the refiner (default backend), torch in one call
    with intra-op threads, and torch in bf16 where the CPU runs it natively."""
    import numpy as np
    import torch

    from agents.perception.centernet import bf16_supported
    from agents.perception.data import frames_for_seed

    threads = os.cpu_count() or 1
    torch.set_num_threads(threads)
    frames = frames_for_seed(0, 100.0, batch, False)
    imgs = np.stack([f.image for f in frames])
    blur = np.array([f.blur_px for f in frames])
    default = _setting(weights, imgs, blur, repeats)
    networks = _network_ratios(
        {b: _detector(weights, OPERATING_THRESHOLD, "fp32", backend=b) for b in ("onnx", "torch")},
        imgs,
        repeats,
    )
    result = {
        "benchmark": "detector",
        **default,
        "precision": "fp32",
        "default_precision": "fp32",
        "batch": batch,
        "threads": threads,
        "resolution_px": list(imgs.shape[2:0:-1]),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "cpu": {
            "capability": torch.backends.cpu.get_cpu_capability(),
            "native_bf16": bf16_supported(),
        },
        "networks": networks,
        "fp32_intra_op": _time_detector(_unsplit(weights), imgs, blur, repeats)["frames_per_s"],
        "fp32_without_refiner": _time_detector(_without_refiner(weights), imgs, blur, repeats)[
            "frames_per_s"
        ],
        "fp32_one_refiner_pass": _time_detector(_one_pass(weights), imgs, blur, repeats)[
            "frames_per_s"
        ],
        "bf16": _time_detector(
            _detector(weights, OPERATING_THRESHOLD, "bf16", backend="torch"), imgs, blur, repeats
        )
        if bf16_supported()
        else None,
        # the other settings: the fast preset's weights, and those with the default's box
        # refiner (balanced), each on both backends
        "fast": {"weights": fast_weights.name, **_setting(fast_weights, imgs, blur, repeats)},
        "balanced": {
            "weights": fast_weights.name,
            "refiner_weights": weights.name,
            **_setting(fast_weights, imgs, blur, repeats, refiner_weights=weights),
            "one_refiner_pass_frames_per_s": _time_detector(
                _one_pass(fast_weights, weights), imgs, blur, repeats
            )["frames_per_s"],
        },
    }
    if int8:
        result["int8"] = _int8_setting(weights, imgs, blur, repeats)
    result["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    # the floors (judged on a quiet machine; the JSON says the load it ran under)
    result["floors"] = FLOORS
    result["meets_floor"] = {
        name: all(block.get(key, 0.0) >= floor for key, floor in FLOORS[name].items())
        for name, block in (("default", result), ("fast", result["fast"]))
    }
    if as_json:
        print(json.dumps(result))
        return
    t = result["torch"]
    line = (
        f"[bold]{result['frames_per_s']:.0f} frames/s[/bold] batched on ONNX Runtime (batch "
        f"{batch}, {threads} threads, fp32), {t['frames_per_s']:.0f} on torch in the same run: "
        f"[bold]{result['speedup_vs_torch']:.2f}x[/bold]; single image p50 "
        f"{result['latency_ms_p50']} ms (torch {t['latency_ms_p50']} ms); "
        f"{result['fp32_one_refiner_pass']:.0f} frames/s with one box-refiner pass instead of "
        f"two, {result['fp32_without_refiner']:.0f} without the box refiner; torch in one call "
        f"with intra-op threads {result['fp32_intra_op']:.0f}"
    )
    nets = result["networks"]
    line += "\nthe networks alone, one thread, ONNX Runtime over torch: " + ", ".join(
        f"{name} {block['speedup_vs_torch']:.2f}x" for name, block in nets.items()
    )
    if result["bf16"]:
        b = result["bf16"]
        line += (
            f"\ntorch bf16: {b['frames_per_s']:.0f} frames/s batched; single image p50 "
            f"{b['latency_ms_p50']} ms"
        )
    for name, label in (
        ("fast", f"fast preset ({result['fast']['weights']})"),
        ("balanced", "balanced (the fast network, the default's box refiner)"),
    ):
        b = result[name]
        line += (
            f"\n{label}: [bold]{b['frames_per_s']:.0f} frames/s[/bold] batched, torch "
            f"{b['torch']['frames_per_s']:.0f} ({b['speedup_vs_torch']:.2f}x); single image p50 "
            f"{b['latency_ms_p50']} ms"
        )
    if "int8" in result:
        q = result["int8"]
        line += (
            f"\nint8 (the default's networks quantised): [bold]{q['frames_per_s']:.0f} frames/s"
            f"[/bold] batched, fp32 {q['fp32']['frames_per_s']:.0f} in the same run "
            f"({q['speedup_vs_fp32']:.2f}x); single image p50 {q['latency_ms_p50']} ms"
        )
    met = result["meets_floor"]
    line += (
        "\nfloors (quiet machine; load average "
        f"{' '.join(f'{x:.2f}' for x in result['load_average'])} at the start): default "
        f"{FLOORS['default']['frames_per_s']:.0f} frames/s and "
        f"{FLOORS['default']['speedup_vs_torch']:.1f}x torch "
        f"{'met' if met['default'] else 'not met'}, fast {FLOORS['fast']['frames_per_s']:.0f} "
        f"frames/s {'met' if met['fast'] else 'not met'}"
    )
    Console().print(line)
