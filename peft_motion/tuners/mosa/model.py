"""The MoSA tuner: finds the layers named by ``groups``/``target_modules`` and wraps them in MoSA layers."""

from __future__ import annotations

from dataclasses import replace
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

    def add_weighted_adapter(
        self, adapters: list[str], weights: list[float], adapter_name: str, combination_type: str = "cat"
    ) -> None:
        """A new adapter ``adapter_name`` blending ``adapters`` (e.g. 0.5 x cyclist + 0.5 x skater), as LoRA's.

        ``"cat"`` concatenates the factors (rank = the sum of the ranks, scaling 1, the weights and each adapter's
        scaling folded into B): its delta is exactly ``sum_i weights[i] * delta_i``. ``"linear"`` (equal ranks) sums
        ``sqrt(w_i * s_i)``-scaled A and B factors, as LoRA does: same rank, not the exact blend. All adapters must
        target the same modules with the same layout.
        """
        if adapter_name in self.peft_config:
            raise ValueError(f"Adapter {adapter_name!r} already exists; pick a new name.")
        unknown = [name for name in adapters if name not in self.peft_config]
        if unknown or len(adapters) != len(weights) or not adapters:
            raise ValueError(
                f"add_weighted_adapter needs one weight per existing adapter; unknown {unknown}, "
                f"{len(adapters)} adapters, {len(weights)} weights (known: {sorted(self.peft_config)})"
            )
        configs = [self.peft_config[name] for name in adapters]
        shared = ("target_modules", "groups", "conv_layout", "qkv_parts")
        differing = [key for key in shared if len({repr(getattr(c, key)) for c in configs}) > 1]
        if differing:
            raise ValueError(
                f"add_weighted_adapter: the adapters differ in {differing}; they must target the same layers"
            )
        ranks = [c.r for c in configs]
        if combination_type == "cat":
            rank = sum(ranks)
        elif combination_type == "linear":
            if len(set(ranks)) > 1:
                raise ValueError(f"combination_type='linear' needs equal ranks, got {ranks}; use 'cat'")
            rank = ranks[0]
        else:
            raise ValueError(f"combination_type must be 'cat' or 'linear', got {combination_type!r}")
        self.peft_config[adapter_name] = replace(
            configs[0], r=rank, mosa_alpha=float(rank), mosa_dropout=0.0, init_weights=True
        )
        self.inject_adapter(self.model, adapter_name)
        for module in self.model.modules():
            if isinstance(module, MoSALayer) and adapter_name in module.mosa_A:
                module.blend(adapter_name, adapters, weights, combination_type)
        self.set_adapter(self.active_adapters)  # the new adapter is created trainable; keep the active ones
