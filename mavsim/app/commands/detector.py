"""``mavsim train-detector``, ``mavsim eval-detector`` and ``mavsim bench detector``."""

from __future__ import annotations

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

DEFAULT_EVAL_SEEDS = "0-11"
# kept in step with agents.perception.train.RefinerConfig.time_budget_s and
# agents.perception.centernet.OPERATING_THRESHOLD (tests/test_detector.py checks):
REFINER_BUDGET_S = 2700.0
OPERATING_THRESHOLD = 0.5
DETECTOR_FLOOR_FRAMES_PER_S = 300.0  # the detector issue's floor: batch 11, 320 x 192, 2 cores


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
    "auto (default: bf16 where the CPU runs it natively, else fp32), fp32, or bf16 (bfloat16 "
    "autocast: 2-3x faster on CPUs with AMX or AVX-512 BF16, boxes differ slightly)."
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
):
    from agents.perception import TinyCenterNetDetector

    if precision not in ("auto", "fp32", "bf16"):
        raise UserError(f"--precision {precision!r}: expected auto, fp32 or bf16")
    try:
        return TinyCenterNetDetector(
            weights,
            score_threshold=threshold,
            precision=precision,
            refiner_weights=refiner_weights,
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

    Two stages: the dense network (until --steps or --time-budget-s), then (accurate preset)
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
    )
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
        except (OSError, ValueError, KeyError, TypeError):
            raise UserError(
                f"--refiner-only: {old} (the dense network's training record) is missing or "
                "unreadable; train both stages instead"
            ) from None
    else:
        with Progress(*columns, console=con) as progress:
            task = progress.add_task("dense network", total=planned_steps(cfg), loss=float("nan"))
            model, info = train(
                cfg, lambda step, parts: progress.update(task, completed=step, loss=parts["loss"])
            )
        note = budget_note(
            info["steps_done"], info["steps_planned"], info["train_s"], time_budget_s
        )
        if note:
            con.print(note, style="yellow", highlight=False, soft_wrap=True)
    refiner = None
    if refined:
        with Progress(*columns, console=con) as progress:
            task = progress.add_task("box refiner", total=ref_cfg.steps, loss=float("nan"))
            refiner, ref_info = train_refiner(
                model,
                ref_cfg,
                lambda step, parts: progress.update(task, completed=step, loss=parts["loss"]),
            )
        info = {**info, "refiner": ref_info}
    save_model(model, out, refiner)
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
    )
    con.print(eval_table(report))
    ref = info.get("refiner")
    typer.echo(
        f"wrote {out}, {card_path(out, preset)} ({info['steps_done']} steps, {info['train_s']} s"
        + (f"; refiner {ref['steps_done']} steps, {ref['train_s']} s)" if ref else ")")
    )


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
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """AP@0.5, precision, recall, F1 and mean IoU by fog and distance on held-out seeds."""
    from agents.perception.card import eval_table
    from agents.perception.evaluate import evaluate_detector

    if preset not in (*PRESET_WEIGHTS, BALANCED):
        raise UserError(
            f"--preset {preset!r}: expected one of {', '.join((*PRESET_WEIGHTS, BALANCED))}"
        )
    if preset == BALANCED:
        det = _detector(
            _weights(weights, "fast"), threshold, precision, refiner_weights=WEIGHTS_PATH
        )
    else:
        det = _detector(_weights(weights, preset), threshold, precision)
    report = evaluate_detector(det, parse_seeds(seeds), views)
    if as_json:
        print(json.dumps(report))
    else:
        Console().print(eval_table(report))


def _unsplit(weights: Path):
    """The fp32 detector with the batch in one call (intra-op threads only), for comparison."""
    det = _detector(weights, OPERATING_THRESHOLD, "fp32")
    det.split_batch = False
    return det


def _without_refiner(weights: Path):
    """The fp32 detector without its box refiner (the dense boxes), for comparison."""
    det = _detector(weights, OPERATING_THRESHOLD, "fp32")
    det.refiner = None
    return det


def _one_pass(weights: Path, refiner_weights: Path | None = None, precision: str = "fp32"):
    """The detector with one box-refiner pass instead of two, for comparison."""
    det = _detector(weights, OPERATING_THRESHOLD, precision, refiner_weights=refiner_weights)
    det.refine_passes = 1
    return det


def _time_detector(det, imgs: np.ndarray, blur_px: np.ndarray, repeats: int) -> dict:
    import numpy as np

    """Median batched frames/s (one descheduled burst does not move it), best batch, and the
    single-image latency percentiles; each frame with its camera's blur, as in an episode."""
    batch = imgs.shape[0]
    for _ in range(3):
        det.detect(imgs, blur_px=blur_px)
    per_batch = []
    for _ in range(repeats):
        t = time.perf_counter()
        det.detect(imgs, blur_px=blur_px)
        per_batch.append(time.perf_counter() - t)
    lat = []
    for k in range(max(10, repeats)):
        t = time.perf_counter()
        det.detect(imgs[k % batch], blur_px=blur_px[k % batch])
        lat.append(time.perf_counter() - t)
    return {
        "frames_per_s": round(batch / float(np.median(per_batch)), 1),
        "frames_per_s_best": round(batch / float(np.min(per_batch)), 1),
        "latency_ms_p50": round(1e3 * float(np.percentile(lat, 50)), 2),
        "latency_ms_p99": round(1e3 * float(np.percentile(lat, 99)), 2),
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
) -> None:
    """Batched CPU throughput at 320 x 192 and single-image latency, threads = cores available,
    in fp32 and (where the CPU runs it natively, then the default) bf16; fp32 also in one call
    and without the box refiner, for comparison; and the fast and balanced settings (default
    precision)."""
    import numpy as np
    import torch

    from agents.perception.centernet import bf16_supported
    from agents.perception.data import frames_for_seed

    threads = os.cpu_count() or 1
    torch.set_num_threads(threads)
    frames = frames_for_seed(0, 100.0, batch, False)
    imgs = np.stack([f.image for f in frames])
    blur = np.array([f.blur_px for f in frames])
    result = {
        "benchmark": "detector",
        **_time_detector(_detector(weights, OPERATING_THRESHOLD, "fp32"), imgs, blur, repeats),
        "precision": "fp32",
        "default_precision": "bf16" if bf16_supported() else "fp32",
        "batch": batch,
        "threads": threads,
        "resolution_px": list(imgs.shape[2:0:-1]),
        "cpu": {
            "capability": torch.backends.cpu.get_cpu_capability(),
            "native_bf16": bf16_supported(),
        },
        "fp32_intra_op": _time_detector(_unsplit(weights), imgs, blur, repeats)["frames_per_s"],
        "fp32_without_refiner": _time_detector(_without_refiner(weights), imgs, blur, repeats)[
            "frames_per_s"
        ],
        "fp32_one_refiner_pass": _time_detector(_one_pass(weights), imgs, blur, repeats)[
            "frames_per_s"
        ],
        "bf16": _time_detector(_detector(weights, OPERATING_THRESHOLD, "bf16"), imgs, blur, repeats)
        if bf16_supported()
        else None,
        # the other settings, in the default precision: the fast preset's weights, and those
        # with the default's box refiner (balanced)
        "fast": {
            "weights": fast_weights.name,
            **_time_detector(_detector(fast_weights, OPERATING_THRESHOLD), imgs, blur, repeats),
        },
        "balanced": {
            "weights": fast_weights.name,
            "refiner_weights": weights.name,
            **_time_detector(
                _detector(fast_weights, OPERATING_THRESHOLD, refiner_weights=weights),
                imgs,
                blur,
                repeats,
            ),
            "one_refiner_pass_frames_per_s": _time_detector(
                _one_pass(fast_weights, weights, "auto"), imgs, blur, repeats
            )["frames_per_s"],
        },
    }
    # the floor, per setting in its default precision (each one's median batch)
    result["floor_frames_per_s"] = DETECTOR_FLOOR_FRAMES_PER_S
    result["meets_floor"] = {
        name: block["frames_per_s"] >= DETECTOR_FLOOR_FRAMES_PER_S
        for name, block in (
            ("default", result["bf16"] or result),
            ("fast", result["fast"]),
            ("balanced", result["balanced"]),
        )
    }
    if as_json:
        print(json.dumps(result))
        return
    line = (
        f"[bold]{result['frames_per_s']:.0f} frames/s[/bold] batched (batch {batch}, "
        f"{threads} threads, fp32); single image p50 {result['latency_ms_p50']} ms, "
        f"p99 {result['latency_ms_p99']} ms (the batch split over threads; "
        f"{result['fp32_intra_op']:.0f} frames/s in one call with intra-op threads; "
        f"{result['fp32_one_refiner_pass']:.0f} with one box-refiner pass instead of two; "
        f"{result['fp32_without_refiner']:.0f} frames/s without the box refiner)"
    )
    if result["bf16"]:
        b = result["bf16"]
        line += (
            f"\nbf16: {b['frames_per_s']:.0f} frames/s batched; single image p50 "
            f"{b['latency_ms_p50']} ms"
        )
    else:
        line += "\nbf16: not run (this CPU has neither AMX nor AVX512_BF16: fp32 is the default)"
    f = result["fast"]
    line += (
        f"\nfast preset ({f['weights']}): [bold]{f['frames_per_s']:.0f} frames/s[/bold] batched; "
        f"single image p50 {f['latency_ms_p50']} ms"
    )
    b = result["balanced"]
    line += (
        f"\nbalanced (the fast network, the default's box refiner): [bold]{b['frames_per_s']:.0f} "
        f"frames/s[/bold] batched; single image p50 {b['latency_ms_p50']} ms"
    )
    met = result["meets_floor"]
    line += f"\nfloor {DETECTOR_FLOOR_FRAMES_PER_S:.0f} frames/s batched: " + ", ".join(
        f"{name} {'met' if ok else 'not met'}" for name, ok in met.items()
    )
    Console().print(line)
