"""The PA tuner: wraps the convs named by ``groups``/``target_modules`` in PA layers."""

from __future__ import annotations

from typing import ClassVar

from torch import nn

from ..base import AdditiveTuner
from .layer import Conv2d, ParallelLayer


class ParallelModel(AdditiveTuner):
    """
    Creates a parallel-adapter (PA) model, the full-rank baseline of the MoSA paper. Use it through PEFT:

    Example:

        ```py
        >>> import peft_motion  # registers PA with PEFT
        >>> from peft import get_peft_model
        >>> from peft_motion import ParallelConfig, YNet, YNetConfig

        >>> model = get_peft_model(YNet(YNetConfig()), ParallelConfig(groups=["encoder"]))
        ```

    Attributes:
        model ([`~torch.nn.Module`]): the model being adapted.
        peft_config ([`ParallelConfig`]): the configuration per adapter name.
    """

    prefix: str = "parallel_"
    tuner_layer_cls = ParallelLayer
    layers_mapping: ClassVar[dict[type[nn.Module], type[ParallelLayer]]] = {nn.Conv2d: Conv2d}
