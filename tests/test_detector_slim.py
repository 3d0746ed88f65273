"""Slimming the dense network (agents/perception/slim.py) and the slimmed weights file format."""

from __future__ import annotations

import pytest
import torch

from agents.perception import WeightsError
from agents.perception.centernet import TinyCenterNet, load_weights, save_model
from agents.perception.slim import slim


@pytest.fixture(scope="module")
def net() -> TinyCenterNet:
    torch.manual_seed(0)
    model = TinyCenterNet((16, 32, 64), 64, "add").eval()
    # distinct BatchNorm scales and statistics, so the kept channels are a real choice
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.weight.uniform_(-1.0, 1.0)
                m.bias.uniform_(-0.2, 0.2)
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    return model


def test_slimming_to_the_same_widths_changes_nothing(net) -> None:
    x = torch.rand(2, 3, 64, 96)
    with torch.no_grad():
        assert torch.equal(net(x), slim(net, net.inner).eval()(x))


def test_slimming_keeps_the_largest_scales_in_order(net) -> None:
    small = slim(net, (24, 40, 40, 24))
    assert small.inner == (24, 40, 40, 24)
    gamma = net.stage8[0][1].weight.detach()
    kept = torch.sort(torch.argsort(gamma.abs(), descending=True)[:40]).values
    assert torch.equal(small.stage8[0][1].weight, gamma[kept])
    assert torch.equal(small.stage8[0][0].weight, net.stage8[0][0].weight[kept])
    # the next conv reads only the kept channels
    assert small.stage8[1][0].weight.shape[1] == 40
    fuse_gamma = net.fuse[1].weight.detach()
    kept_f = torch.sort(torch.argsort(fuse_gamma.abs(), descending=True)[:24]).values
    assert torch.equal(small.head.weight, net.head.weight[:, kept_f])
    # the layers between the cut channels keep their weights
    assert torch.equal(small.stage16[0][0].weight, net.stage16[0][0].weight)
    assert small(torch.rand(1, 3, 64, 96)).shape == (1, 5, 16, 24)


def test_slimming_refuses_wider_or_concat(net) -> None:
    with pytest.raises(ValueError, match="must not exceed"):
        slim(net, (40, 40, 40, 24))
    with pytest.raises(ValueError, match="'add' fusion"):
        slim(TinyCenterNet((8, 16, 32), 0, "concat"), (8, 16, 16, 16))


def test_slimmed_weights_round_trip(net, tmp_path) -> None:
    small = slim(net, (24, 40, 40, 24)).eval()
    path = tmp_path / "slim.pt"
    save_model(small, path)
    loaded, refiner = load_weights(path)
    assert refiner is None and loaded.inner == (24, 40, 40, 24)
    x = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        assert torch.equal(loaded(x), small(x))
    # a full-width network's file has no 'inner' entry (files of earlier versions load as before)
    save_model(net, tmp_path / "full.pt")
    assert "inner" not in torch.load(tmp_path / "full.pt", weights_only=True)


@pytest.mark.parametrize(
    "inner", [[24, 40, 40], [0, 40, 40, 24], ["24", 40, 40, 24], [True, 40, 40, 24], 7]
)
def test_a_bad_inner_entry_is_one_clear_error(net, tmp_path, inner) -> None:
    path = tmp_path / "bad.pt"
    save_model(slim(net, (24, 40, 40, 24)), path)
    blob = torch.load(path, weights_only=True)
    blob["inner"] = inner
    torch.save(blob, path)
    with pytest.raises(WeightsError, match=r"bad\.pt: 'inner' must be four channel counts"):
        load_weights(path)


def test_distillation_is_zero_at_the_teacher_and_grows_away_from_it() -> None:
    from agents.perception.train import distill_loss

    torch.manual_seed(1)
    teacher = torch.randn(2, 5, 12, 20)
    assert float(distill_loss(teacher, teacher, 3.0)) == pytest.approx(0.0, abs=1e-5)
    near = distill_loss(teacher + 0.1, teacher, 3.0)
    far = distill_loss(teacher + 1.0, teacher, 3.0)
    assert 0.0 < float(near) < float(far)


def test_train_slim_is_deterministic_and_narrower() -> None:
    import dataclasses

    from agents.perception.train import preset_config, train_slim

    cfg = dataclasses.replace(
        preset_config("fast"),
        batch=2,
        views_per_scene=2,
        shuffle_buffer=4,
        slim_inner=(8, 16, 16, 8),
        slim_steps=2,
        threads=1,
    )
    torch.manual_seed(0)
    full = TinyCenterNet(cfg.widths, cfg.context, cfg.fusion)
    a, info = train_slim(cfg, full, prefetch=False)
    b, _ = train_slim(cfg, full, prefetch=False)
    assert a.inner == (8, 16, 16, 8) and info["steps_done"] == 2 and info["data_seed"] == 1
    assert info["from_inner"] == [16, 32, 32, 16]
    for (k, va), vb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.equal(va, vb), k


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("widths", 5, "'widths' must be three channel counts"),
        ("widths", [None, 1, 2], "'widths' must be three channel counts"),
        ("widths", [16, 32, 10**9], "'widths' must be three channel counts"),
        ("context", -1, "'context' must be a channel count"),
        ("context", 2.5, "'context' must be a channel count"),
    ],
)
def test_bad_widths_or_context_are_one_clear_error(net, tmp_path, key, value, match) -> None:
    path = tmp_path / "bad.pt"
    save_model(net, path)
    blob = torch.load(path, weights_only=True)
    blob[key] = value
    torch.save(blob, path)
    with pytest.raises(WeightsError, match=rf"bad\.pt: {match}"):
        load_weights(path)
