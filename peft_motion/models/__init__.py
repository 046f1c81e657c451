"""The forecasting models: Y-Net / Y-Net-Mod (transformers + timm) and the Level 5 ViT planner."""

from .ynet import YNet, YNetConfig, YNetMod, YNetModConfig, YNetOutput, YNetPrediction


__all__ = ["YNet", "YNetConfig", "YNetMod", "YNetModConfig", "YNetOutput", "YNetPrediction"]
