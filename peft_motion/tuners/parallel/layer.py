"""PA layer: a frozen conv plus a full-rank parallel conv on the same input, ``y = W x + P x``.

The parallel weight is stored as ``parallel_layer.<adapter>.weight``, so a saved adapter has the authors' key names
(``...parallel_layer.weight``). Without several wrappers in the way, the forward is one conv with ``W + P``.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ..base import AdditiveTunerLayer
from .config import ParallelConfig


class ParallelLayer(AdditiveTunerLayer):
    """State of the PA layers: one parallel conv per adapter."""

    adapter_layer_names: tuple[str, ...] = ("parallel_layer",)
    other_param_names: tuple[str, ...] = ()

    def __init__(self, base_layer: nn.Module) -> None:
        super().__init__(base_layer)
        self.parallel_layer = nn.ModuleDict({})


class Conv2d(nn.Module, ParallelLayer):
    """PA on an ``nn.Conv2d``."""

    # nn.Module comes first in the MRO (PEFT's convention), so its placeholder forward would shadow the mixin's
    forward = AdditiveTunerLayer.forward

    def __init__(self, base_layer: nn.Module, adapter_name: str, config: ParallelConfig, module_name: str = ""):
        super().__init__()
        ParallelLayer.__init__(self, base_layer)
        self.module_name = module_name
        self._active_adapter = adapter_name
        self.update_layer(adapter_name, config, inference_mode=config.inference_mode)

    @classmethod
    def expected_shapes(cls, base_layer: nn.Conv2d, config: ParallelConfig, module_name: str) -> dict[str, tuple]:
        return {"parallel_layer.weight": tuple(base_layer.weight.shape)}

    def update_layer(self, adapter_name: str, config: ParallelConfig, inference_mode: bool = False) -> None:
        """Create (or re-create) the parallel conv of ``adapter_name``."""
        base = self.get_base_layer()
        conv = nn.Conv2d(
            base.in_channels, base.out_channels, base.kernel_size, base.stride, base.padding, base.dilation,
            groups=base.groups, bias=False, padding_mode=base.padding_mode,
        )  # fmt: skip
        if config.init_weights:
            nn.init.zeros_(conv.weight)
        else:
            nn.init.kaiming_uniform_(conv.weight, a=math.sqrt(5))
        self.parallel_layer[adapter_name] = conv
        self._finish_update(adapter_name, inference_mode)

    def get_delta_weight(self, adapter: str) -> torch.Tensor:
        return self.parallel_layer[adapter].weight

    def foldable(self, adapter: str) -> bool:
        return True

    def forward_with_weight(self, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        base = self.get_base_layer()
        return base._conv_forward(x, weight, base.bias)

    def adapter_forward(self, x: torch.Tensor, adapter: str) -> torch.Tensor:
        return self.parallel_layer[adapter](x)

    def __repr__(self) -> str:
        return "parallel." + super().__repr__()
