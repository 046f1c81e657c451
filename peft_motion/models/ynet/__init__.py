"""Y-Net and Y-Net-Mod: configurations, models, heatmaps, sampling; importing registers them with the transformers
Auto classes and with timm."""

from transformers import AutoConfig, AutoModel

from .configuration_ynet import YNET_PRESETS, YNetConfig, YNetModConfig
from .modeling_ynet import YNet, YNetMod, YNetOutput, YNetPrediction, YNetPreTrainedModel
from .timm_ynet import checkpoint_filter_fn  # registers the timm entry points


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
    "checkpoint_filter_fn",
    "register_auto_classes",
]
