"""Y-Net and Y-Net-Mod: configurations, models, heatmaps, sampling; importing registers them with the Auto classes."""

from transformers import AutoConfig, AutoModel

from .configuration_ynet import YNET_PRESETS, YNetConfig, YNetModConfig
from .modeling_ynet import YNet, YNetMod, YNetOutput, YNetPrediction, YNetPreTrainedModel


def register_auto_classes() -> None:
    """Register ``ynet`` / ``ynet_mod`` with ``AutoConfig`` and ``AutoModel`` (idempotent)."""
    for config_cls, model_cls in ((YNetConfig, YNet), (YNetModConfig, YNetMod)):
        AutoConfig.register(config_cls.model_type, config_cls, exist_ok=True)
        AutoModel.register(config_cls, model_cls, exist_ok=True)


register_auto_classes()

__all__ = [
    "YNET_PRESETS",
    "YNet",
    "YNetConfig",
    "YNetMod",
    "YNetModConfig",
    "YNetOutput",
    "YNetPreTrainedModel",
    "YNetPrediction",
    "register_auto_classes",
]
