"""PEFT methods of peft_motion: MoSA and the parallel-adapter (PA) baseline; importing registers both."""

from .cards import install_card_hook
from .loading import install_atomic_loading
from .mosa import MoSAConfig, MoSAModel
from .parallel import ParallelConfig, ParallelModel


install_card_hook()
install_atomic_loading()


__all__ = ["MoSAConfig", "MoSAModel", "ParallelConfig", "ParallelModel"]
