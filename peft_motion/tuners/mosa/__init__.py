"""MoSA (motion style adapters) as a PEFT method, registered as ``PeftType.MOSA`` with the prefix ``mosa_``."""

from ..base import register_peft_method
from .config import MoSAConfig
from .layer import Conv2d, Linear, MoSALayer
from .model import MoSAModel
from .selection import GroupSelection, select_groups


__all__ = ["Conv2d", "GroupSelection", "Linear", "MoSAConfig", "MoSALayer", "MoSAModel", "select_groups"]

register_peft_method(name="mosa", config_cls=MoSAConfig, model_cls=MoSAModel, prefix="mosa_")
