"""The MoSA tuner: finds the layers named by ``groups``/``target_modules`` and wraps them in MoSA layers."""

from __future__ import annotations

from typing import ClassVar

from torch import nn

from ..base import AdditiveTuner
from .layer import Conv2d, Linear, MoSALayer


class MoSAModel(AdditiveTuner):
    """
    Creates a MoSA (motion style adapter) model from a pretrained forecaster. Use it through PEFT:

    Example:

        ```py
        >>> import peft_motion  # registers MoSA with PEFT
        >>> from peft import get_peft_model
        >>> from peft_motion import MoSAConfig, YNetMod, YNetModConfig

        >>> model = get_peft_model(YNetMod(YNetModConfig()), MoSAConfig(r=3, groups=["agent"]))
        >>> model.print_trainable_parameters()  # only the agent-motion encoder's adapters
        ```

    Pass ``adapter_names=[...]`` (one name per sample, ``"__base__"`` for none) to the forward of the
    `PeftModel` in eval mode to answer a batch that mixes adapters.

    Attributes:
        model ([`~torch.nn.Module`]): the model being adapted.
        peft_config ([`MoSAConfig`]): the configuration per adapter name.
    """

    prefix: str = "mosa_"
    tuner_layer_cls = MoSALayer
    layers_mapping: ClassVar[dict[type[nn.Module], type[MoSALayer]]] = {nn.Conv2d: Conv2d, nn.Linear: Linear}
