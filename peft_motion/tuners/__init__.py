"""PEFT methods of peft_motion: MoSA and the parallel-adapter (PA) baseline; importing registers both."""

from .mosa import MoSAConfig, MoSAModel
from .parallel import ParallelConfig, ParallelModel


__all__ = ["MoSAConfig", "MoSAModel", "ParallelConfig", "ParallelModel"]
