"""The forecasting models: Y-Net / Y-Net-Mod (transformers + timm) and the Level 5 ViT planner."""

from .vit_l5 import ViTPlanner, ViTPlannerConfig, ViTPlannerOutput
from .ynet import YNet, YNetConfig, YNetMod, YNetModConfig, YNetOutput, YNetPrediction


__all__ = [
    "ViTPlanner",
    "ViTPlannerConfig",
    "ViTPlannerOutput",
    "YNet",
    "YNetConfig",
    "YNetMod",
    "YNetModConfig",
    "YNetOutput",
    "YNetPrediction",
]
