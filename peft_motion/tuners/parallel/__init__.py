"""The parallel-adapter (PA) baseline as a PEFT method, registered as ``PeftType.PARALLEL``, prefix ``parallel_``."""

from ..base import register_peft_method
from .config import ParallelConfig
from .layer import Conv2d, ParallelLayer
from .model import ParallelModel


__all__ = ["Conv2d", "ParallelConfig", "ParallelLayer", "ParallelModel"]

register_peft_method(name="parallel", config_cls=ParallelConfig, model_cls=ParallelModel, prefix="parallel_")
