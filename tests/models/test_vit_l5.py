"""The Level 5 ViT-Tiny raster planner: structure, the authors' masked MSE loss, loading and errors."""

import pytest
import torch
import torch.nn.functional as F
from transformers import AutoModel

from peft_motion.models.vit_l5 import ViTPlanner, ViTPlannerConfig


def _small(seed=0, **overrides):
    torch.manual_seed(seed)
    return ViTPlanner(ViTPlannerConfig(image_size=32, **overrides)).eval()


def _targets(batch=3, steps=12, seed=0):
    generator = torch.Generator().manual_seed(seed)
    availabilities = (torch.rand(batch, steps, generator=generator) > 0.3).float()
    return (
        torch.randn(batch, steps, 2, generator=generator),
        torch.randn(batch, steps, 1, generator=generator),
        availabilities,
    )


def test_default_planner_is_vit_tiny_with_five_channels_and_36_outputs():
    model = ViTPlanner(ViTPlannerConfig())
    shapes = {n: tuple(p.shape) for n, p in model.named_parameters()}
    assert shapes["model.patch_embed.proj.weight"] == (192, 5, 16, 16)
    assert shapes["model.head.weight"] == (36, 192)
    assert shapes["model.blocks.11.attn.qkv.weight"] == (576, 192)
    assert len([n for n in shapes if n.endswith("attn.qkv.weight")]) == 12
    assert "weights_scaling" in model.state_dict()
    out = model.eval()(torch.rand(1, 5, 224, 224))
    assert out.positions.shape == (1, 12, 2) and out.yaws.shape == (1, 12, 1) and out.loss is None


def test_loss_is_the_authors_masked_mse():
    model = _small(weights_scaling=[1.0, 2.0, 0.5])
    image = torch.rand(3, 5, 32, 32)
    positions, yaws, availabilities = _targets()
    out = model(image, positions, yaws, availabilities)
    outputs = model.model(image)
    targets = torch.cat([positions, yaws], 2).view(3, -1)
    weights = (availabilities[..., None] * torch.tensor([1.0, 2.0, 0.5])).view(3, -1)
    assert torch.allclose(out.loss, torch.mean(F.mse_loss(outputs, targets, reduction="none") * weights))
    assert torch.allclose(torch.cat([out.positions, out.yaws], -1).view(3, -1), outputs)


def test_unavailable_steps_do_not_contribute():
    model = _small()
    image = torch.rand(2, 5, 32, 32)
    positions, yaws, _ = _targets(batch=2)
    availabilities = torch.zeros(2, 12)
    availabilities[:, :4] = 1
    base = model(image, positions, yaws, availabilities).loss
    positions[:, 4:] += 100.0
    assert torch.equal(model(image, positions, yaws, availabilities).loss, base)


def test_save_pretrained_round_trip_and_official_checkpoint(tmp_path):
    model = _small(seed=3)
    image = torch.rand(2, 5, 32, 32)
    model.save_pretrained(tmp_path / "hf")
    loaded = AutoModel.from_pretrained(tmp_path / "hf").eval()
    assert type(loaded) is ViTPlanner and torch.equal(loaded(image).positions, model(image).positions)
    torch.save({f"module.{k}": v for k, v in model.state_dict().items()}, tmp_path / "vit_tiny.pth")
    official = ViTPlanner.from_official_checkpoint(tmp_path / "vit_tiny.pth", config=model.config)
    assert torch.equal(official(image).positions, model(image).positions)


def test_official_checkpoint_of_another_shape_is_reported(tmp_path):
    torch.save(_small(future_num_frames=5).state_dict(), tmp_path / "other.pth")
    with pytest.raises(ValueError, match="does not match vit_tiny_patch16_224 with 5 channels and 12 steps"):
        ViTPlanner.from_official_checkpoint(tmp_path / "other.pth", config=ViTPlannerConfig(image_size=32))


@pytest.mark.parametrize(
    "image_shape, message",
    [((2, 3, 32, 32), r"image must be \(B, 5, 32, 32\), got \(2, 3, 32, 32\)"), ((5, 32, 32), "image must be")],
)
def test_wrong_raster_shape_is_rejected(image_shape, message):
    with pytest.raises(ValueError, match=message):
        _small()(torch.rand(*image_shape))


def test_partial_or_misshaped_targets_are_rejected():
    model = _small()
    image = torch.rand(3, 5, 32, 32)
    positions, yaws, availabilities = _targets()
    with pytest.raises(ValueError, match="needs target_positions, target_yaws and target_availabilities"):
        model(image, positions)
    with pytest.raises(ValueError, match=r"target_yaws must have shape \(3, 12, 1\)"):
        model(image, positions, yaws[..., 0], availabilities)
