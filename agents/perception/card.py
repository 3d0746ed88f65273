"""The model card written next to trained weights: data recipe, settings, evaluation table."""

from __future__ import annotations

import json
from pathlib import Path

from agents.perception.centernet import CANDIDATE_NMS_IOU
from agents.perception.data import (
    TRAIN_FOGS,
    TRAIN_MIN_HEIGHT_PX,
    TRAIN_MIN_TRANSMISSION,
    TRAIN_SEED_BASE,
    VISIBLE_MIN,
)
from agents.perception.evaluate import BOOTSTRAP_RESAMPLES
from agents.perception.refine import (
    CROP_COLS,
    CROP_ROWS,
    MAX_HEIGHT_PX,
    REFINE_PASSES,
    RESCORE_WEIGHT,
    WINDOW_ASPECT,
    WINDOW_PAD_PX,
    WINDOW_SCALE,
)
from agents.perception.train import PRESET_REFINER, RefinerConfig, preset_config

CARD_NAMES = {"accurate": "MODEL_CARD.md", "fast": "MODEL_CARD_FAST.md"}


def card_path(weights: Path, preset: str = "accurate") -> Path:
    """The model card of a preset's weights: MODEL_CARD.md (accurate) or MODEL_CARD_FAST.md
    next to the weights file (two presets' weights can share a folder)."""
    return Path(weights).with_name(CARD_NAMES[preset])


def _num(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _ap_cell(block: dict) -> str:
    """AP50 and, where the report has one, its scene-bootstrap 95 % interval."""
    ci = block.get("ap50_ci95")
    return _num(block["ap50"]) + (f" ({ci[0]:.2f}-{ci[1]:.2f})" if ci else "")


def eval_table(report: dict) -> str:
    """Markdown table: AP@0.5 overall / within 60 m (with their scene-bootstrap 95 % intervals,
    where present) / per band, precision, recall, F1, IoU."""
    bands = list(next(iter(report.values()))["by_distance"])
    head = (
        "| fog | AP50 | AP50 <= 60 m | "
        + " | ".join(f"AP50 {b} m" for b in bands)
        + " | precision | recall | F1 | mean IoU | GT |"
    )
    sep = "|" + "---|" * (8 + len(bands))
    rows = [head, sep]
    for name, r in report.items():
        cells = [name, _ap_cell(r), _ap_cell(r["within_60m"])]
        cells += [_num(r["by_distance"][b]["ap50"]) for b in bands]
        cells += [
            _num(r["precision"]),
            _num(r["recall"]),
            _num(r["f1"]),
            _num(r["mean_iou"]),
            str(r["n_gt"]),
        ]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def _without_history(info: dict) -> dict:
    out = {k: v for k, v in info.items() if k != "history"}
    for part in ("refiner", "slim"):
        if isinstance(out.get(part), dict):
            out[part] = {k: v for k, v in out[part].items() if k != "history"}
    return out


def _fog_list(fogs: list | tuple) -> str:
    """A fog mix as the card prints it: "clear, clear, 400 m, ..."."""
    return ", ".join("clear" if f is None else f"{f:g} m" for f in fogs)


def _slim_text(info: dict | None, teacher_steps: int) -> str:
    """The card's slimming paragraph (empty for a network trained at its final widths)."""
    if not info:
        return ""
    inner = "/".join(str(v) for v in info["inner"])
    full = "/".join(str(v) for v in info["from_inner"])
    refiner_note = (
        " The box refiner below was trained on the full network's detections, before the"
        " slimming; `mavsim train-detector` trains it on the slimmed network's, so the command"
        " above regenerates this file's dense network but not its refiner."
        if info.get("refiner_on_full_network")
        else ""
    )
    return f"""
**Slimmed** (`agents/perception/slim.py`): the {teacher_steps}-step network's inner channels
(stage 4's middle conv, stage 8's first two, the fusion conv) cut from {full} to {inner}, keeping
those with the largest BatchNorm scale |gamma| (as network slimming does); then fine-tuned
{info["steps_done"]} steps ({info["frames_seen"]} frames, scene stream of seed {info["data_seed"]})
in {info["train_s"]} s, AdamW lr {info["lr"]} cosine, float32, on the loss above plus a
distillation term from the full network (its heatmap's binary KL divergence per cell and L1 to
its box maps weighted by its heatmap). The full network is not shipped.{refiner_note}
"""


def _refiner_text(info: dict | None) -> str:
    """The card's box-refiner paragraph (empty for weights without one)."""
    if not info:
        return ""
    c = info["config"]
    blur = (
        """
The frame's motion blur goes in too: the camera's own (k px, from speed x exposure: metadata
that `detect(images, blur_px=...)` takes and the episode passes; estimated from the pixels
where unknown, `agents/perception/blur.py`) widens each window by k - 1 px, the hidden layer
also sees (k - 1) / window width, and the refiner places the smear's box (half a pixel right
of the figure for an even k, taken off after)."""
        if c.get("blur_input")
        else ""
    )
    quality = (
        "the IoU of that box with the pedestrian (IoU-aware scoring: a box it cannot place "
        "ranks low)"
        if c.get("score_target", "presence") == "iou"
        else "the probability that the window holds one"
    )
    warmup = (
        f" (rising linearly over the first {c['warmup_steps']} steps)"
        if c.get("warmup_steps")
        else ""
    )
    start = ", fine-tuned from a trained refiner" if info.get("fine_tuned") else ""
    return f"""
## Box refiner
A second stage (`agents/perception/refine.py`): each detection shorter than
{MAX_HEIGHT_PX:g} px is re-read from the image in a window {WINDOW_SCALE} x its height
+ {WINDOW_PAD_PX:g} px tall, {WINDOW_ASPECT:g} x as wide, sampled {CROP_ROWS} x {CROP_COLS}
(rows x columns); a small CNN (widths {c["width"]}/{2 * c["width"]}/{4 * c["width"]}, one
hidden layer of 128) regresses the pedestrian's box in window units and {quality}; the
score becomes the geometric mean of the detector's score and that. Trained in float32 on
{c["frames"]} frames of training stream {c["seed"] + c["stream_offset"]} (scenes the dense
network never saw; fog drawn from [{_fog_list(c.get("fogs", TRAIN_FOGS))}]): the dense
network's detections (score >= {c["det_threshold"]}, box NMS at IoU
{c.get("candidate_nms_iou", 0.5)}) that overlap a pedestrian by IoU >= {c["pos_iou"]} learn its
box, those that overlap nothing
(IoU < {c["neg_iou"]}) learn "none", and every pedestrian enters once more with a jittered
box; {info["samples"]} windows ({info["positives"]} with a pedestrian), AdamW lr {c["lr"]}
cosine{warmup}, batch {c["batch"]}, {info["steps_done"]} steps{start},
{c["box_weight"]} x L1 box + BCE, random flips; {info["train_s"]} s (of which data
{info["data_s"]} s) on {c["threads"]} thread(s).{blur}
"""


def write_model_card(
    path: Path,
    train_info: dict,
    report: dict,
    eval_seeds: list[int],
    views: int,
    threshold: float,
    inference: str = "fp32",
    refine_passes: int = REFINE_PASSES,
    backend: str = "onnx",
) -> None:
    """Write the model card (``card_path``) and the raw numbers (JSON) next to the weights;
    ``refine_passes``: the refiner passes of the detector the evaluation ran, ``backend`` its
    inference backend."""
    cfg = train_info["config"]
    widths = "/".join(str(w) for w in cfg.get("widths", (12, 24, 48)))
    context = int(cfg.get("context", 0))
    fused = (
        "the stride-8 features projected (1x1) and added into stride 4, one 3x3 conv"
        if cfg.get("fusion", "concat") == "add"
        else "stride 8 upsampled and concatenated with stride 4, one 3x3 conv"
    )
    arch = (
        f"a three-scale conv backbone (strides 4, 8 and 16, widths {widths}/{context}, "
        f"BatchNorm + ReLU), the stride-16 context added into stride 8; {fused}"
        if context
        else f"a two-scale conv backbone (strides 4 and 8, widths {widths}, BatchNorm + ReLU); "
        f"{fused}"
    )
    reg = "L1 log size / offset"
    if cfg.get("dense_regression"):
        reg += (
            " at every cell of each pedestrian's central region (Gaussian-weighted, "
            "normalised per pedestrian)"
        )
        if cfg.get("dense_neighbours", 0):
            reg += f" and the cells within {cfg['dense_neighbours']} of its centre cell"
    else:
        reg += " at the centre cells"
    loss = f"{cfg['size_weight']} x L1 log size + {cfg['offset_weight']} x L1 offset"
    if cfg.get("giou_weight", 0.0):
        loss += f" + {cfg['giou_weight']} x GIoU of the decoded box"
    preset = cfg.get("preset", "accurate")
    default = preset_config(preset)
    command = "mavsim train-detector" + ("" if preset == "accurate" else f" --preset {preset}")
    command += f" --seed {cfg['seed']} --out {path.name}"
    if cfg.get("steps", default.steps) != default.steps:
        command += f" --steps {cfg['steps']}"
    command += f" --threads {cfg['threads']}"
    if not cfg.get("bf16", False):
        command += " --fp32"
    if PRESET_REFINER[preset]:
        budget = f"""The box refiner alone, on the dense network already in the file:
`mavsim train-detector --refiner-only --seed {cfg["seed"]} --out {path.name}` (its own
`--refiner-budget-s`, {RefinerConfig().time_budget_s:g} s by default; the time it took is
below). bf16 training needs a CPU with AMX or AVX512_BF16; elsewhere it runs in fp32 (other
weights), and slower (about 0.8 s a step on a 2-core AVX-512 Xeon without either), so its
cosine spans {default.fp32_steps} steps instead of {default.steps}: a whole schedule within the
1800 s budget rather than one cut short."""
        title = "TinyCenterNet pedestrian detector (mavsim)"
    else:
        budget = f"""The {preset} preset: a smaller network than the default detector's and no
box refiner, for more frames/s at a lower AP (the default's card, MODEL_CARD.md, has its
numbers); float32 on a CPU without AMX / AVX512_BF16, bf16 on one with."""
        title = f"TinyCenterNet pedestrian detector, {preset} preset (mavsim)"
    precision = (
        "bfloat16 autocast (AMX / AVX-512 BF16; weights and loss in float32)"
        if train_info.get("bf16")
        else "float32"
    )
    shuffle = (
        f", drawn through a shuffle buffer of {cfg['shuffle_buffer']} frames (a batch mixes "
        "scenes and fogs)"
        if cfg.get("shuffle_buffer", 0) > 1
        else ""
    )
    fogs = _fog_list(cfg.get("fogs", TRAIN_FOGS))
    refiner = _refiner_text(train_info.get("refiner"))
    times = "twice" if refine_passes == 2 else f"{refine_passes} times"
    passes = (
        ""
        if refine_passes == 1
        else f" {times} (each pass on the boxes of the one before, in a window centred on them, "
        f"after NMS at IoU {CANDIDATE_NMS_IOU:g} in the dense scores' order; each rescored from "
        "the dense score)"
    )
    refined = (
        f"; boxes under {MAX_HEIGHT_PX:g} px then go through the box refiner (below){passes} "
        "and box NMS runs again (decoding keeps every box whose refined score can still reach the "
        f"threshold: score >= threshold^{1 / (1 - RESCORE_WEIGHT):g}, and the candidates' own "
        f"NMS is looser, IoU {CANDIDATE_NMS_IOU:g}: two pedestrians side by side may overlap "
        "until refined)"
        if refiner
        else ""
    )
    backend_text = "ONNX Runtime" if backend == "onnx" else "torch"
    clear = report.get("clear", next(iter(report.values()), {}))
    hw = clear.get("within_60m", {}).get("ap50_ci95_half_width")
    half = f" (within 60 m, clear: +-{hw:.3f})" if hw is not None else ""
    text = f"""# {title}

Weights: `{path.name}` (torch state dict, `torch.load(weights_only=True)`). Regenerate with
`{command}`
(bit-identical for the same seed, thread count and precision on the same machine; the
`--time-budget-s` cut-off, 1800 s by default, stops a slower machine early: the steps done are
below). {budget}

## Model
CenterNet-style, from scratch: {arch};
one head with a pedestrian heatmap, log box size and centre offset. Decoding: every heatmap
cell a candidate (no 3x3 peak picking: it drops people standing side by side), top 128 per
image, box NMS IoU 0.5{refined}, operating score threshold {threshold} (chosen for F1 within
60 m on validation seeds 100-111, not the evaluation seeds).

## Data recipe
Online renders of random `foggy_highway` variants (road straight / curved / winding, 2-4
lanes, 4-30 vehicles/km/lane, 12-40 pedestrians 3-200 m ahead, 20-160 distractors/km,
airlight 0.65-0.9, daylight 0.6-1.2, exposure 0-12 ms, noise 0.5-4 DN), fog drawn from
[{fogs}]; {cfg.get("views_per_scene", 12)} views per scene (random agents and times){shuffle},
random horizontal flips. Scene seeds
start at {TRAIN_SEED_BASE}; evaluation seeds are below it (held out). Positives: pedestrians with
visible fraction >= {VISIBLE_MIN}, at least {TRAIN_MIN_HEIGHT_PX:g} px tall and fog transmission
>= {TRAIN_MIN_TRANSMISSION}; other partly visible pedestrians are ignored in the loss.

## Training
AdamW, lr {cfg["lr"]} cosine, weight decay {cfg["weight_decay"]}, batch {cfg["batch"]},
{train_info["steps_done"]} steps ({train_info["frames_seen"]} frames) in {train_info["train_s"]} s
on {cfg["threads"]} CPU thread(s), {precision}; CenterNet focal loss + {loss};
{reg}. Seed {cfg["seed"]}.
{_slim_text(train_info.get("slim"), train_info["steps_done"])}{refiner}
## Evaluation
Held-out seeds {eval_seeds[0]}..{eval_seeds[-1]}, {views} views each, per fog condition;
inference in {inference} on {backend_text} (`mavsim eval-detector --backend onnx|torch
--precision fp32|bf16` gives the others), each frame with its camera's blur (metadata, as in an
episode). The seeds were never used to train, tune or pick weights. Ground truth: pedestrians with
visible fraction >= {VISIBLE_MIN} inside the image (however far or fogged); COCO 101-point AP at
IoU 0.5 over all detections scoring >= 0.01; precision / recall / F1 / mean IoU at the operating
threshold {threshold}. In brackets: the 95 % interval
of AP over the evaluation scenes resampled with replacement ({BOOTSTRAP_RESAMPLES} draws), the
spread another set of {len(eval_seeds)} scenes would give{half}.

{eval_table(report)}

## Inference
`TinyCenterNetDetector(backend="onnx")`, the default: the BatchNorm-folded networks exported
(opset 17) at first load into a cache keyed by this file's SHA-256 (`$MAVSIM_CACHE_DIR`, else
`~/.cache/mavsim`; `mavsim train-detector` fills it) and run by ONNX Runtime, float32, one
intra-op thread per session and one part of a batch per core (`agents/perception/
onnx_backend.py`). `backend="torch"` runs the same weights in eager torch (float32, or bf16 where
the CPU runs it natively); the same boxes to float rounding.
"""
    card_path(path, preset).write_text(text)
    path.with_name(path.stem + "_eval.json").write_text(
        json.dumps(
            {
                "train": _without_history(train_info),
                "eval_precision": inference,
                "eval_backend": backend,
                "eval_seeds": [eval_seeds[0], eval_seeds[-1]],
                "eval": report,
            },
            indent=1,
        )
    )
