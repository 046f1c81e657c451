"""Last-block attention maps of the ViT planner: the recomputed softmax is the layer's, queries, adapters, the figure."""

import copy

import matplotlib
import pytest
import torch

from peft_motion import prepare_for_adaptation
from peft_motion.models.vit_attention import ego_pixel, last_block_attention, plot_attention, raster_rgb
from peft_motion.models.vit_l5 import ViTPlanner, ViTPlannerConfig


matplotlib.use("Agg")


@pytest.fixture(scope="module")
def planner():
    torch.manual_seed(0)
    return ViTPlanner(ViTPlannerConfig(in_channels=5)).eval()


@pytest.fixture(scope="module")
def image():
    torch.manual_seed(1)
    return torch.rand(2, 5, 224, 224)


def _full_attention(planner, image):
    """Every head's attention matrix of the last block and the block's attention output, from hooks."""
    attention = planner.model.blocks[-1].attn
    seen = {}
    hooks = [
        attention.register_forward_pre_hook(lambda m, args: seen.setdefault("x", args[0])),
        attention.register_forward_hook(lambda m, args, out: seen.setdefault("out", out)),
    ]
    with torch.no_grad():
        planner(image=image)
        x = seen["x"]
        b, n, c = x.shape
        q, k, v = (
            attention.qkv(x).reshape(b, n, 3, attention.num_heads, c // attention.num_heads).permute(2, 0, 3, 1, 4)
        )
        weights = (q @ k.transpose(-2, -1) * attention.scale).softmax(-1)
        rebuilt = attention.proj((weights @ v).transpose(1, 2).reshape(b, n, c))
    for hook in hooks:
        hook.remove()
    return weights, rebuilt, seen["out"]


def test_maps_are_rows_of_the_layers_own_attention(planner, image):
    weights, rebuilt, output = _full_attention(planner, image)
    torch.testing.assert_close(rebuilt, output, atol=1e-5, rtol=1e-4)  # the softmax is what the layer applied
    cls = last_block_attention(planner, image, "cls")
    assert cls.shape == (2, 14, 14)
    torch.testing.assert_close(cls.flatten(1), weights[:, :, 0, 1:].mean(1))
    assert ((cls.sum((1, 2)) > 0) & (cls.sum((1, 2)) < 1)).all()  # the rest goes to the CLS token itself
    ego = ego_pixel()  # (56, 112): patch row 7, column 3 -> token 1 + 7 * 14 + 3
    assert ego == (56.0, 112.0)
    torch.testing.assert_close(last_block_attention(planner, image, ego).flatten(1), weights[:, :, 102, 1:].mean(1))


def test_adaptation_changes_the_map_only_once_the_adapter_moves(planner, image):
    before = last_block_attention(planner, image, ego_pixel())
    adapted, _ = prepare_for_adaptation(copy.deepcopy(planner), "mosa", r=2, groups=["attention_qv"])
    torch.testing.assert_close(last_block_attention(adapted, image, ego_pixel()), before)  # B = 0 at init
    adapted.train()
    with torch.no_grad():
        for name, parameter in adapted.named_parameters():
            if "mosa_B" in name and "blocks.11." in name:
                parameter.normal_(0, 20.0)  # large: the random ViT attends almost uniformly
    after = last_block_attention(adapted, image, ego_pixel())
    assert (after - before).abs().max() > 10 * before.std() and adapted.training  # mode restored


def test_query_outside_the_raster_and_non_vit_models_are_refused(planner, image):
    with pytest.raises(ValueError, match=r"query pixel \(300, 10\) is outside the 224 px raster"):
        last_block_attention(planner, image, (300, 10))
    with pytest.raises(TypeError, match="not a ViT planner"):
        last_block_attention(torch.nn.Linear(2, 2), image)


def test_figure_overlays_each_map_and_outlines_the_ego(planner, image, tmp_path):
    raster = torch.zeros(5, 224, 224)
    raster[2:, 100:124, 40:70] = 0.5  # semantic RGB
    raster[1, 108:116, 52:60] = 1.0  # the ego box (history 0: channels agents, ego, R, G, B)
    picture = raster_rgb(raster)
    assert picture.shape == (224, 224, 3) and picture[112, 56].tolist() == pytest.approx([0.0, 0.8, 0.0])
    assert picture[112, 45].tolist() == [0.5] * 3 and raster_rgb(raster[:2])[0, 0].tolist() == [1.0] * 3
    no_map = raster.clone()
    no_map[2:] = 0  # zero semantic channels: white, as l5kit's empty map
    assert raster_rgb(no_map)[112, 45].tolist() == [1.0] * 3
    maps = {"base": last_block_attention(planner, image[:1])[0], "MoSA": torch.rand(14, 14)}
    figure = plot_attention(raster, maps, ego_pixel())
    assert [axis.get_title() for axis in figure.axes] == ["base", "MoSA"]
    assert len(figure.axes[0].images) == 3  # raster, attention, boxes on top
    outline = figure.axes[0].patches[0]
    assert (outline.get_x(), outline.get_y(), outline.get_width()) == (48, 112, 16)
    figure.savefig(tmp_path / "attention.png")
    assert (tmp_path / "attention.png").stat().st_size > 1000
