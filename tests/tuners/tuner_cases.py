"""The table of (tiny model, PEFT config) cases the tuner battery runs over, and their seeded inputs.

Importable on its own so that a fresh Python process (the reload test) can rebuild the same base models.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn

import peft_motion
from peft_motion import MoSAConfig, ParallelConfig


class TinyConv(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 6, 3, padding=1)
        self.conv2 = nn.Conv2d(6, 4, 3, padding=1)
        self.head = nn.Linear(4, 2)

    def forward(self, x):
        h = self.conv2(torch.relu(self.conv1(x)))
        return self.head(h.mean(dim=(2, 3)))


class TinyMLP(nn.Module):
    def __init__(self):
        super().__init__()
        self.lin0 = nn.Linear(8, 16)
        self.lin1 = nn.Linear(16, 4)

    def forward(self, x):
        return self.lin1(torch.relu(self.lin0(x)))


TINY_YNET = {
    "semantic_classes": 2, "obs_len": 2, "pred_len": 3, "waypoints": (2,), "encoder_channels": (4, 4, 8, 8, 8),
    "decoder_channels": (8, 8, 8, 4, 4), "template_size": 64,
}  # fmt: skip


def tiny_ynet() -> nn.Module:
    return peft_motion.YNet(peft_motion.YNetConfig(**TINY_YNET))


def tiny_ynet_mod() -> nn.Module:
    return peft_motion.YNetMod(peft_motion.YNetModConfig(**TINY_YNET))


def tiny_vit() -> nn.Module:
    import timm

    return timm.create_model(
        "vit_tiny_patch16_224", pretrained=False, img_size=32, patch_size=16, depth=2, embed_dim=32, num_heads=2,
        num_classes=6,
    )  # fmt: skip


BATCH = 3  # the mixed-batch test names one adapter per sample: default, other, __base__


def image_inputs(generator: torch.Generator) -> tuple:
    return (torch.randn(BATCH, 3, 32, 32, generator=generator),)


def mlp_inputs(generator: torch.Generator) -> tuple:
    return (torch.randn(BATCH, 8, generator=generator),)


def ynet_inputs(generator: torch.Generator) -> tuple:
    scene = torch.rand(1, TINY_YNET["semantic_classes"], 32, 32, generator=generator)  # shared by the batch
    observed = torch.rand(BATCH, TINY_YNET["obs_len"], 32, 32, generator=generator) * 2
    return scene, observed


@dataclass
class Case:
    name: str
    make_model: Callable[[], nn.Module]
    make_inputs: Callable[[torch.Generator], tuple]
    config_cls: type
    config_kwargs: dict[str, Any] = field(default_factory=dict)

    def base_model(self) -> nn.Module:
        torch.manual_seed(0)
        return self.make_model().eval()

    def inputs(self) -> tuple:
        return self.make_inputs(torch.Generator().manual_seed(1))

    def config(self, **overrides) -> Any:
        return self.config_cls(**{**self.config_kwargs, **overrides})


def output_of(model: nn.Module, inputs: tuple, **kwargs) -> torch.Tensor:
    """The tensor a case compares: logits for the tiny models and the ViT, goal logits for Y-Net."""
    out = model(*inputs, **kwargs)
    return out.goal_logits if hasattr(out, "goal_logits") else out


CASES = [
    Case("conv-kernel", TinyConv, image_inputs, MoSAConfig, {"r": 2, "target_modules": ["conv1", "conv2"]}),
    Case("conv-factorized", TinyConv, image_inputs, MoSAConfig,
         {"r": 2, "target_modules": ["conv1", "conv2"], "conv_layout": "factorized"}),
    Case("conv-dropout", TinyConv, image_inputs, MoSAConfig,
         {"r": 1, "target_modules": ["conv1", "conv2"], "mosa_dropout": 0.1}),
    Case("mlp", TinyMLP, mlp_inputs, MoSAConfig, {"r": 2, "target_modules": ["lin0", "lin1"]}),
    Case("ynet-kernel", tiny_ynet, ynet_inputs, MoSAConfig, {"r": 1, "groups": ["encoder"]}),
    Case("ynet-factorized", tiny_ynet, ynet_inputs, MoSAConfig,
         {"r": 2, "groups": ["stage0", "stage2"], "conv_layout": "factorized"}),
    Case("ynet_mod-kernel", tiny_ynet_mod, ynet_inputs, MoSAConfig, {"r": 3, "groups": ["scene", "fusion"]}),
    Case("ynet_mod-factorized", tiny_ynet_mod, ynet_inputs, MoSAConfig,
         {"r": 1, "groups": ["agent"], "conv_layout": "factorized"}),
    Case("vit-qv-mlp", tiny_vit, image_inputs, MoSAConfig, {"r": 2, "groups": ["attention_qv", "mlp"]}),
    Case("conv-parallel", TinyConv, image_inputs, ParallelConfig, {"target_modules": ["conv1", "conv2"]}),
    Case("ynet_mod-parallel", tiny_ynet_mod, ynet_inputs, ParallelConfig, {"groups": ["agent"]}),
]  # fmt: skip
CASES_BY_NAME = {case.name: case for case in CASES}
