"""Module-group presets: what each group covers and the parameter counts of the paper's configurations."""

from __future__ import annotations

import pytest
import torch
from peft import get_peft_model
from torch import nn
from tuner_cases import tiny_vit, tiny_ynet

import peft_motion
from peft_motion import MoSAConfig, ParallelConfig, YNet, YNetConfig, YNetMod, YNetModConfig


def trainable(model) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def short_term_ynet() -> YNet:
    return YNet(YNetConfig.from_preset("sdd_shortterm"))


def expected_kernel_count(model: nn.Module, prefix: str, r: int) -> int:
    """9 r (C_in + C_out) for every 3x3 conv under ``prefix``: the formula of the authors' conv adapter."""
    convs = [m for n, m in model.named_modules() if n.startswith(prefix) and isinstance(m, nn.Conv2d)]
    return sum(9 * r * (m.in_channels + m.out_channels) for m in convs)


@pytest.mark.parametrize(("r", "count"), [(1, 8_190), (2, 16_380), (3, 24_570), (8, 65_520)])
def test_mosa_on_all_nine_short_term_encoder_convs_matches_the_formula(r, count):
    model = short_term_ynet()
    assert expected_kernel_count(model, "encoder.", r) == count
    peft_model = get_peft_model(model, MoSAConfig(r=r, groups=["encoder"]))
    assert trainable(peft_model) == count
    assert len(peft_model.base_model.targeted_module_names) == 9


def test_parallel_adapter_on_the_short_term_encoder_has_225216_parameters():
    assert trainable(get_peft_model(short_term_ynet(), ParallelConfig(groups=["encoder"]))) == 225_216


def test_default_groups_are_the_whole_encoder_for_ynet():
    peft_model = get_peft_model(short_term_ynet(), MoSAConfig())
    assert peft_model.peft_config["default"].groups == ["encoder"]
    assert trainable(peft_model) == 8_190


@pytest.mark.parametrize(
    ("groups", "count"),
    [(["scene"], 1_782), (["agent"], 1_800), (["fusion"], 4_608), (["scene", "fusion"], 6_390), (["encoder"], 8_190)],
)
def test_ynet_mod_groups_cover_their_branch(groups, count):
    peft_model = get_peft_model(YNetMod(YNetModConfig()), MoSAConfig(r=1, groups=groups))
    assert trainable(peft_model) == count
    names = peft_model.base_model.targeted_module_names
    prefixes = {
        "scene": "encoder.scene_stages.",
        "agent": "encoder.motion_stages.",
        "fusion": "encoder.fusion_stages.",
    }
    wanted = tuple(prefixes[g] for g in groups if g in prefixes) or ("encoder.",)
    assert names and all(name.startswith(wanted) for name in names)


def test_ynet_stage_groups_cover_one_stage_each():
    names = get_peft_model(short_term_ynet(), MoSAConfig(groups=["stage0", "stage3"])).base_model.targeted_module_names
    assert sorted(names) == ["encoder.stages.0.0", "encoder.stages.3.1", "encoder.stages.3.3"]


def test_vit_groups_cover_qkv_mlp_and_single_blocks():
    model = get_peft_model(tiny_vit(), MoSAConfig(r=2, groups=["attention_qv"]))
    assert model.base_model.targeted_module_names == ["blocks.0.attn.qkv", "blocks.1.attn.qkv"]
    model = get_peft_model(tiny_vit(), MoSAConfig(r=2, groups=["mlp"]))
    assert model.base_model.targeted_module_names == ["blocks.0.mlp.fc1", "blocks.0.mlp.fc2", "blocks.1.mlp.fc1",
                                                      "blocks.1.mlp.fc2"]  # fmt: skip
    model = get_peft_model(tiny_vit(), MoSAConfig(r=2, groups=["blocks.1"]))
    assert sorted(model.base_model.targeted_module_names) == [
        "blocks.1.attn.proj", "blocks.1.attn.qkv", "blocks.1.mlp.fc1", "blocks.1.mlp.fc2"
    ]  # fmt: skip


def test_authors_l5_vit_adapter_has_21504_parameters_per_block():
    import timm

    vit = timm.create_model("vit_tiny_patch16_224", pretrained=False, in_chans=5, num_classes=36)
    assert trainable(get_peft_model(vit, MoSAConfig(r=8, groups=["attention_qv", "mlp"]))) == 12 * 21_504


def test_a_vit_inside_a_wrapper_is_found_under_its_path():
    class Planner(nn.Module):
        def __init__(self):
            super().__init__()
            self.model = tiny_vit()

        def forward(self, x):
            return self.model(x)

    peft_model = get_peft_model(Planner(), MoSAConfig(groups=["attention_qv"]))
    assert peft_model.base_model.targeted_module_names == ["model.blocks.0.attn.qkv", "model.blocks.1.attn.qkv"]


def test_unknown_group_lists_the_valid_groups_of_the_model_type():
    with pytest.raises(ValueError, match=r"Unknown group 'agent' for model type 'ynet'.*stage0, stage1, stage2"):
        get_peft_model(tiny_ynet(), MoSAConfig(groups=["agent"]))
    with pytest.raises(ValueError, match="scene, agent, fusion, encoder"):
        get_peft_model(YNetMod(YNetModConfig()), MoSAConfig(groups=["stage0"]))
    with pytest.raises(ValueError, match="attention_qv, mlp, blocks.0, blocks.1"):
        get_peft_model(tiny_vit(), MoSAConfig(groups=["attention"]))


def test_groups_on_a_model_without_presets_ask_for_target_modules():
    with pytest.raises(ValueError, match="pass `target_modules`"):
        get_peft_model(nn.Sequential(nn.Conv2d(1, 1, 3)), MoSAConfig(groups=["encoder"]))


def test_groups_and_a_target_list_are_combined():
    config = MoSAConfig(groups=["stage0"], target_modules=["goal_decoder.predictor"])
    names = get_peft_model(short_term_ynet(), config).base_model.targeted_module_names
    assert sorted(names) == ["encoder.stages.0.0", "goal_decoder.predictor"]


def test_real_short_term_ynet_is_unchanged_at_init():
    model = short_term_ynet().eval()
    scene, maps = torch.rand(1, 6, 64, 64), torch.rand(2, 8, 64, 64)
    expected = model(scene, maps).goal_logits
    peft_model = get_peft_model(model, MoSAConfig(groups=["encoder"]))
    torch.testing.assert_close(peft_model(scene, maps).goal_logits, expected, rtol=0, atol=1e-6)
    assert isinstance(peft_model.get_base_model(), peft_motion.YNet)
