"""The fast preset (its own shipped weights, training settings, card and CLI) and the balanced
setting (the fast network with the default's box refiner)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from agents.perception import (
    FAST_WEIGHTS_PATH,
    WEIGHTS_PATH,
    TinyCenterNetBalancedDetector,
    TinyCenterNetDetector,
    TinyCenterNetFastDetector,
    WeightsError,
)
from agents.perception.centernet import load_weights, to_tensor
from agents.perception.data import evaluation_set
from agents.perception.evaluate import evaluate_detector
from agents.perception.refine import CROP_COLS, CROP_ROWS
from agents.perception.train import PRESET_REFINER, PRESETS, TrainConfig, preset_config


@pytest.fixture(scope="module")
def fast() -> TinyCenterNetFastDetector:
    torch.set_num_threads(2)
    return TinyCenterNetFastDetector()


def test_fast_weights_are_small_and_match_the_preset() -> None:
    assert FAST_WEIGHTS_PATH.is_file(), (
        "run `mavsim train-detector --preset fast` to regenerate the fast preset's weights"
    )
    assert FAST_WEIGHTS_PATH.stat().st_size <= 5 * 1024 * 1024
    model, refiner = load_weights(FAST_WEIGHTS_PATH)
    cfg = preset_config("fast")
    assert refiner is None and not PRESET_REFINER["fast"]
    assert model.widths == tuple(cfg.widths) and model.context == cfg.context
    n_fast = sum(p.numel() for p in model.parameters())
    n_default = sum(p.numel() for p in load_weights(WEIGHTS_PATH)[0].parameters())
    assert n_fast < n_default / 2, (n_fast, n_default)  # 49.5 k against 147.5 k (slimmed)


@pytest.fixture(scope="module")
def fast_report(fast: TinyCenterNetFastDetector) -> dict:
    """The fast weights on the small fixed held-out set of test_detector.py."""
    return evaluate_detector(
        fast, [0, 1, 2, 3, 4, 5], views=6, fogs={"clear": None, "mor_50m": 50.0}
    )


def test_fast_model_finds_pedestrians_and_loses_them_in_fog(fast_report: dict) -> None:
    """The real fast model: a working detector in clear weather (AP50 within 60 m well above
    chance), and fog takes pedestrians from it too."""
    clear, fog = fast_report["clear"], fast_report["mor_50m"]
    assert clear["within_60m"]["n_gt"] >= 60
    assert clear["by_distance"]["0-30"]["ap50"] >= 0.7, clear["by_distance"]["0-30"]
    assert clear["within_60m"]["ap50"] >= 0.5, clear["within_60m"]
    assert fog["ap50"] < clear["ap50"], (fog["ap50"], clear["ap50"])


def test_fast_model_is_deterministic_and_scene_nameable(fast: TinyCenterNetFastDetector) -> None:
    from mavsim.app.hosts import load_class

    frames = evaluation_set([2], None, views=3)
    imgs = np.stack([f.image for f in frames])
    a, b = fast.detect(imgs), fast.detect(imgs)
    assert all(np.array_equal(x.boxes_xyxy_px, y.boxes_xyxy_px) for x, y in zip(a, b, strict=True))
    assert sum(len(d.scores) for d in a) > 0
    for name in ("tiny_centernet_fast", "tiny_centernet_balanced"):
        cls = load_class(name, "detector")
        assert issubclass(cls, TinyCenterNetDetector)


@pytest.fixture(scope="module")
def balanced() -> TinyCenterNetBalancedDetector:
    torch.set_num_threads(2)
    return TinyCenterNetBalancedDetector()


def test_balanced_is_the_fast_network_with_the_default_refiner(
    balanced: TinyCenterNetBalancedDetector, fast: TinyCenterNetFastDetector
) -> None:
    default = TinyCenterNetDetector()
    assert balanced.refiner is not None and default.refiner is not None and balanced.uses_blur
    crops = torch.rand((16, 3, CROP_ROWS, CROP_COLS), generator=torch.Generator().manual_seed(0))
    frames = evaluation_set([2], None, views=3)
    imgs = np.stack([f.image for f in frames])
    with torch.inference_mode():
        blur = torch.zeros(16)
        assert torch.equal(balanced.refiner(crops, blur), default.refiner(crops, blur)), (
            "not the default's box refiner"
        )
        x = to_tensor(imgs)
        assert torch.equal(balanced.model(x), fast.model(x)), "not the fast preset's network"
    # the refiner moves the fast network's boxes
    a = balanced.detect(imgs, blur_px=np.array([f.blur_px for f in frames]))
    b = fast.detect(imgs)
    assert sum(len(d.scores) for d in a) > 0
    assert any(
        len(x.scores) != len(y.scores) or not np.array_equal(x.boxes_xyxy_px, y.boxes_xyxy_px)
        for x, y in zip(a, b, strict=True)
    )


def test_balanced_finds_more_than_the_fast_preset(
    balanced: TinyCenterNetBalancedDetector, fast_report: dict
) -> None:
    """The real balanced setting on the small fixed held-out set: the default's refiner lifts
    the fast network's AP50 within 60 m (0.63 -> 0.82 there), and fog still takes its toll."""
    report = evaluate_detector(
        balanced, [0, 1, 2, 3, 4, 5], views=6, fogs={"clear": None, "mor_50m": 50.0}
    )
    clear, fog = report["clear"], report["mor_50m"]
    assert clear["within_60m"]["ap50"] >= 0.75, clear["within_60m"]
    assert clear["within_60m"]["ap50"] >= fast_report["clear"]["within_60m"]["ap50"] + 0.1
    assert fog["ap50"] < clear["ap50"], (fog["ap50"], clear["ap50"])


def test_a_refiner_file_without_a_refiner_is_named(tmp_path) -> None:
    with pytest.raises(WeightsError, match=r"tiny_centernet_fast\.pt: no box refiner"):
        TinyCenterNetDetector(FAST_WEIGHTS_PATH, refiner_weights=FAST_WEIGHTS_PATH)
    missing = tmp_path / "nope.pt"
    with pytest.raises(WeightsError, match=r"nope\.pt: detector weights not found"):
        TinyCenterNetDetector(refiner_weights=missing)
    # refine=False: no refiner is read at all
    det = TinyCenterNetDetector(FAST_WEIGHTS_PATH, refiner_weights=missing, refine=False)
    assert det.refiner is None


def test_presets() -> None:
    assert PRESETS == ("accurate", "fast")
    assert preset_config() == TrainConfig()
    cfg = preset_config("fast", seed=3)
    assert cfg.preset == "fast" and cfg.seed == 3 and cfg.steps < TrainConfig().steps
    with pytest.raises(ValueError, match="preset must be one of"):
        preset_config("tiny")


def test_fast_card_is_its_own_file(tmp_path) -> None:
    """The fast preset's card goes to MODEL_CARD_FAST.md (the default's card stays) and names
    the command that regenerates it."""
    from agents.perception.card import card_path, write_model_card

    report = evaluate_detector(TinyCenterNetFastDetector(), [0], views=1, fogs={"clear": None})
    cfg = preset_config("fast")
    info = {
        "config": {**cfg.__dict__, "widths": list(cfg.widths), "fogs": list(cfg.fogs)},
        "steps_done": 5,
        "bf16": False,
        "frames_seen": 160,
        "train_s": 1.0,
        "history": [],
    }
    out = tmp_path / "tiny_centernet_fast.pt"
    write_model_card(out, info, report, [0], 1, 0.5)
    assert card_path(out, "fast") == tmp_path / "MODEL_CARD_FAST.md"
    text = (tmp_path / "MODEL_CARD_FAST.md").read_text()
    assert "mavsim train-detector --preset fast --seed 0" in text and "fast preset" in text
    assert "Box refiner" not in text and not (tmp_path / "MODEL_CARD.md").exists()


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["train-detector", "--preset", "tiny"], "--preset 'tiny': expected one of accurate, fast"),
        (
            ["train-detector", "--preset", "fast", "--refiner-only"],
            "fast preset has no box refiner",
        ),
        (
            ["eval-detector", "--preset", "tiny"],
            "--preset 'tiny': expected one of accurate, fast, balanced",
        ),
        (["train-detector", "--preset", "balanced"], "nothing of its own to train"),
    ],
)
def test_preset_errors_are_one_line(args: list[str], fragment: str, capsys) -> None:
    from mavsim.app import cli

    with pytest.raises(SystemExit) as exc:
        cli.main(args)
    assert exc.value.code != 0
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err


def test_budget_note_names_the_steps_that_fit() -> None:
    from mavsim.app.commands.detector import budget_note

    assert budget_note(5500, 5500, 1515.6, 1800.0) is None
    note = budget_note(2129, 5500, 1800.3, 1800.0)
    assert note is not None and "\n" not in note
    assert "2129 of 5500" in note and "--steps 2100" in note and "0.67 of its peak" in note
    assert "--steps 100" in budget_note(3, 3000, 1900.0, 1800.0)


@pytest.mark.parametrize("native_bf16", [True, False])
def test_float32_training_plans_a_whole_schedule(native_bf16: bool, monkeypatch) -> None:
    """Where the CPU trains in float32 the accurate preset's cosine spans ``fp32_steps`` (it
    fits the time budget, instead of being cut off part-way); ``--steps`` holds in both."""
    import agents.perception.train as train_mod

    monkeypatch.setattr(train_mod, "bf16_supported", lambda: native_bf16)
    accurate = preset_config("accurate")
    assert train_mod.planned_steps(accurate) == (5500 if native_bf16 else accurate.fp32_steps)
    assert accurate.fp32_steps is not None and accurate.fp32_steps < accurate.steps
    assert train_mod.planned_steps(preset_config("fast")) == 3000
    assert train_mod.planned_steps(preset_config("accurate", steps=7, fp32_steps=None)) == 7
    assert train_mod.planned_steps(dataclasses.replace(accurate, bf16=False)) == (
        accurate.fp32_steps
    )


def test_train_anneals_over_the_planned_steps() -> None:
    """A real float32 run: the cosine runs over ``fp32_steps`` and ends there."""
    from agents.perception.train import train

    cfg = preset_config(
        "fast", steps=50, fp32_steps=2, bf16=False, batch=2, shuffle_buffer=4, threads=1
    )
    _, info = train(cfg, prefetch=False)
    assert info["steps_planned"] == info["steps_done"] == 2
    assert info["history"][0]["lr"] == cfg.lr  # step 1 at the peak (step 2 is not logged)
