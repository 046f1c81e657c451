"""MoSA adapter layers: ``y = W x + scaling * (B A) x`` on a frozen Conv2d or Linear.

- :class:`Conv2d`, layout ``"kernel"`` (loralib 0.1.1, the authors'): ``A (r*k, C_in*k)``, ``B (C_out*k, r*k)``,
  ``delta = (B @ A).view(C_out, C_in, k, k) * scaling`` (a row-major reshape, so official adapters load). Without
  dropout the forward is one conv with ``W + delta``: cheaper than a second conv, and the frozen ``W`` gets no
  gradient of its own.
- :class:`Conv2d`, layout ``"factorized"``: a ``k x k`` conv ``C_in -> r`` then a 1x1 conv ``r -> C_out``.
- :class:`Linear`: ``A (r, in)``, ``B (out, r)``; for a fused ``qkv`` projection only the chosen parts (q and v by
  default) get a rank-r update each, as loralib's ``MergedLinear``: ``A (P*r, in)``, ``B (P*d, r)`` for P parts of
  width d, part p using rows ``p*r:(p+1)*r`` of A and ``p*d:(p+1)*d`` of B.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from ..base import AdditiveTunerLayer
from .config import QKV_PARTS, MoSAConfig


class MoSALayer(AdditiveTunerLayer):
    """State shared by the MoSA layers: per-adapter A, B, rank, scaling and dropout."""

    adapter_layer_names: tuple[str, ...] = ("mosa_A", "mosa_B")
    other_param_names: tuple[str, ...] = ("r", "scaling", "mosa_dropout")

    def __init__(self, base_layer: nn.Module) -> None:
        super().__init__(base_layer)
        self.mosa_A = nn.ParameterDict({})
        self.mosa_B = nn.ParameterDict({})
        self.mosa_dropout = nn.ModuleDict({})
        self.r: dict[str, int] = {}
        self.scaling: dict[str, float] = {}

    def update_layer(self, adapter_name: str, config: MoSAConfig, inference_mode: bool = False) -> None:
        """Create (or re-create) the adapter ``adapter_name`` from ``config``."""
        self._update_layout(adapter_name, config)
        shapes = self.expected_shapes(self.get_base_layer(), config, self.module_name)
        a = torch.empty(shapes["mosa_A"])
        b = torch.empty(shapes["mosa_B"])
        if config.init_weights == "gaussian":
            nn.init.normal_(a, std=1.0 / config.r)
        else:
            nn.init.kaiming_uniform_(a, a=math.sqrt(5))
        if config.init_weights is False:
            nn.init.kaiming_uniform_(b, a=math.sqrt(5))
        else:
            nn.init.zeros_(b)
        self.mosa_A[adapter_name] = nn.Parameter(a)
        self.mosa_B[adapter_name] = nn.Parameter(b)
        self.r[adapter_name] = config.r
        self.scaling[adapter_name] = config.scaling
        dropout = nn.Dropout(config.mosa_dropout) if config.mosa_dropout > 0 else nn.Identity()
        self.mosa_dropout[adapter_name] = dropout.train(self.training)  # a new adapter follows the layer's mode
        self._finish_update(adapter_name, inference_mode)

    def _update_layout(self, adapter_name: str, config: MoSAConfig) -> None:
        """Record layer-type specific per-adapter settings before the weights are created."""

    def _rank_axes(self, adapter: str) -> tuple[tuple[int, ...], int, tuple[int, ...], int]:
        """How to cut A and B into per-part rank blocks: (A block view, A rank axis, B block view, B rank axis)."""
        a, b = self.mosa_A[adapter], self.mosa_B[adapter]
        return (1, *a.shape), 1, (1, *b.shape), 2

    @torch.no_grad()
    def blend(self, target: str, adapters: list[str], weights: list[float], combination_type: str) -> None:
        """Set adapter ``target`` (scaling 1) to the weighted blend of ``adapters`` (see ``add_weighted_adapter``)."""
        present = [(name, w) for name, w in zip(adapters, weights) if name in self.mosa_A]
        if not present:
            return
        a_parts, b_parts = [], []
        for name, weight in present:
            a_view, a_axis, b_view, b_axis = self._rank_axes(name)
            a, b = self.mosa_A[name].view(a_view), self.mosa_B[name].view(b_view)
            factor = weight * self.scaling[name]
            if combination_type == "cat":
                a_parts.append(a)
                b_parts.append(b * factor)
            else:  # LoRA's linear blend: sign on B, magnitude split between the factors
                root = math.sqrt(abs(factor))
                a_parts.append(a * root)
                b_parts.append(b * root * math.copysign(1.0, factor))
        if combination_type == "cat":
            a_new, b_new = torch.cat(a_parts, dim=a_axis), torch.cat(b_parts, dim=b_axis)
        else:
            a_new, b_new = sum(a_parts), sum(b_parts)
        self.mosa_A[target].data.copy_(a_new.reshape(self.mosa_A[target].shape))
        self.mosa_B[target].data.copy_(b_new.reshape(self.mosa_B[target].shape))
        self.scaling[target] = 1.0

    def _dropout_active(self, adapter: str) -> bool:
        dropout = self.mosa_dropout[adapter]
        return isinstance(dropout, nn.Dropout) and dropout.training


class Conv2d(nn.Module, MoSALayer):
    """MoSA on an ``nn.Conv2d`` (both layouts; several adapters may use different layouts)."""

    # nn.Module comes first in the MRO (PEFT's convention), so its placeholder forward would shadow the mixin's
    forward = AdditiveTunerLayer.forward

    def __repr__(self) -> str:
        return "mosa." + super().__repr__()

    other_param_names = MoSALayer.other_param_names + ("conv_layout",)

    def __init__(self, base_layer: nn.Module, adapter_name: str, config: MoSAConfig, module_name: str = ""):
        super().__init__()
        MoSALayer.__init__(self, base_layer)
        self.module_name = module_name
        self.conv_layout: dict[str, str] = {}
        self._active_adapter = adapter_name
        self.update_layer(adapter_name, config, inference_mode=config.inference_mode)

    @classmethod
    def expected_shapes(cls, base_layer: nn.Conv2d, config: MoSAConfig, module_name: str) -> dict[str, tuple]:
        c_out, c_in_per_group, kh, kw = base_layer.weight.shape
        r = config.r
        if config.conv_layout == "kernel":
            if kh != kw:
                raise ValueError(
                    f"conv_layout='kernel' needs a square kernel, but {module_name!r} has {(kh, kw)}; use "
                    "conv_layout='factorized' for this layer."
                )
            return {"mosa_A": (r * kh, c_in_per_group * kh), "mosa_B": (c_out * kh, r * kh)}
        if base_layer.groups != 1:
            raise ValueError(
                f"conv_layout='factorized' needs groups=1, but {module_name!r} has groups={base_layer.groups}; use "
                "conv_layout='kernel' for this layer."
            )
        return {"mosa_A": (r, c_in_per_group, kh, kw), "mosa_B": (c_out, r, 1, 1)}

    def _update_layout(self, adapter_name: str, config: MoSAConfig) -> None:
        self.conv_layout[adapter_name] = config.conv_layout

    def get_delta_weight(self, adapter: str) -> torch.Tensor:
        a, b = self.mosa_A[adapter], self.mosa_B[adapter]
        if self.conv_layout[adapter] == "kernel":
            delta = (b @ a).view(self.get_base_layer().weight.shape)
        else:
            delta = torch.einsum("or,rihw->oihw", b.flatten(1), a)
        return delta * self.scaling[adapter]

    def foldable(self, adapter: str) -> bool:
        return self.conv_layout[adapter] == "kernel" and not self._dropout_active(adapter)

    def forward_with_weight(self, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        base = self.get_base_layer()
        return base._conv_forward(x, weight, base.bias)

    def adapter_forward(self, x: torch.Tensor, adapter: str) -> torch.Tensor:
        base = self.get_base_layer()
        x = self.mosa_dropout[adapter](x)
        if self.conv_layout[adapter] == "kernel":
            return base._conv_forward(x, self.get_delta_weight(adapter).to(x.dtype), None)
        a, b = self.mosa_A[adapter], self.mosa_B[adapter]
        return F.conv2d(base._conv_forward(x, a.to(x.dtype), None), b.to(x.dtype)) * self.scaling[adapter]


def is_fused_qkv(module_name: str, base_layer: nn.Linear) -> bool:
    """Whether a Linear is a fused attention projection with output ``[q | k | v]`` (timm's ``attn.qkv``)."""
    return module_name.rsplit(".", 1)[-1] == "qkv" and base_layer.out_features % len(QKV_PARTS) == 0


class Linear(nn.Module, MoSALayer):
    """MoSA on an ``nn.Linear``; on a fused ``qkv`` projection only ``config.qkv_parts`` are adapted."""

    # nn.Module comes first in the MRO (PEFT's convention), so its placeholder forward would shadow the mixin's
    forward = AdditiveTunerLayer.forward

    def __repr__(self) -> str:
        return "mosa." + super().__repr__()

    other_param_names = MoSALayer.other_param_names + ("qkv_parts",)

    def __init__(self, base_layer: nn.Module, adapter_name: str, config: MoSAConfig, module_name: str = ""):
        super().__init__()
        MoSALayer.__init__(self, base_layer)
        self.module_name = module_name
        self.qkv_parts: dict[str, tuple[int, ...] | None] = {}
        self._active_adapter = adapter_name
        self.update_layer(adapter_name, config, inference_mode=config.inference_mode)

    @staticmethod
    def _parts(base_layer: nn.Linear, config: MoSAConfig, module_name: str) -> tuple[int, ...] | None:
        if config.qkv_parts is None or not is_fused_qkv(module_name, base_layer):
            return None
        return tuple(QKV_PARTS.index(p) for p in config.qkv_parts)

    @classmethod
    def expected_shapes(cls, base_layer: nn.Linear, config: MoSAConfig, module_name: str) -> dict[str, tuple]:
        parts = cls._parts(base_layer, config, module_name)
        if parts is None:
            return {"mosa_A": (config.r, base_layer.in_features), "mosa_B": (base_layer.out_features, config.r)}
        width = base_layer.out_features // len(QKV_PARTS)
        return {"mosa_A": (len(parts) * config.r, base_layer.in_features), "mosa_B": (len(parts) * width, config.r)}

    def _update_layout(self, adapter_name: str, config: MoSAConfig) -> None:
        self.qkv_parts[adapter_name] = self._parts(self.get_base_layer(), config, self.module_name)

    def _rank_axes(self, adapter: str) -> tuple[tuple[int, ...], int, tuple[int, ...], int]:
        if self.qkv_parts[adapter] is None:
            return super()._rank_axes(adapter)
        a, b, _ = self._part_blocks(adapter)
        return tuple(a.shape), 1, tuple(b.shape), 2

    def _part_blocks(self, adapter: str) -> tuple[torch.Tensor, torch.Tensor, int]:
        """A as (P, r, in), B as (P, d, r), and the part width d."""
        a, b, r = self.mosa_A[adapter], self.mosa_B[adapter], self.r[adapter]
        num_parts = len(self.qkv_parts[adapter])
        width = b.shape[0] // num_parts
        return a.view(num_parts, r, -1), b.view(num_parts, width, r), width

    def get_delta_weight(self, adapter: str) -> torch.Tensor:
        parts = self.qkv_parts[adapter]
        if parts is None:
            return (self.mosa_B[adapter] @ self.mosa_A[adapter]) * self.scaling[adapter]
        a, b, width = self._part_blocks(adapter)
        delta = a.new_zeros(len(QKV_PARTS), width, a.shape[-1])
        delta[list(parts)] = torch.bmm(b, a)
        return delta.flatten(0, 1) * self.scaling[adapter]

    def adapter_forward(self, x: torch.Tensor, adapter: str) -> torch.Tensor:
        a, b = self.mosa_A[adapter].to(x.dtype), self.mosa_B[adapter].to(x.dtype)
        low = F.linear(self.mosa_dropout[adapter](x), a)
        parts = self.qkv_parts[adapter]
        if parts is None:
            return F.linear(low, b) * self.scaling[adapter]
        a_blocks, b_blocks, width = self._part_blocks(adapter)
        up = torch.einsum("...pr,pdr->...pd", low.unflatten(-1, a_blocks.shape[:2]), b_blocks.to(x.dtype))
        out = up.new_zeros(*up.shape[:-2], len(QKV_PARTS), width)
        out[..., list(parts), :] = up
        return out.flatten(-2) * self.scaling[adapter]
