"""Inference-only conv + (add) + ReLU in one oneDNN call on CPU.

In a no-grad forward at 192-px crops in bf16, the ReLUs and the skip-cache sums are about a third of a
trajectory decode (``bench/bench_inference.py``): each is one more pass over a map-sized tensor. oneDNN applies
them as post-ops of the convolution instead (``torch.ops.mkldnn._convolution_pointwise``, the op torch's
inductor emits for the same pattern). Where that op cannot run or must not (gradients needed, not CPU, a conv
that is not a plain ``nn.Conv2d``, forward hooks, a build without oneDNN, inside :func:`plain_ops`), the same
result is computed with the usual ops. In fp32 both give the same numbers to float rounding; in bf16 the fused sum
adds before rounding to bfloat16 (on the real benchmark, top-20 ADE moves by at most 0.003 px, FDE not at all).
"""

from __future__ import annotations

from contextlib import contextmanager
from contextvars import ContextVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.nn.modules import module as module_state


_FUSION_ENABLED = ContextVar("peft_motion_fusion_enabled", default=True)  # per thread / task, not process-wide
_HAS_FUSED_CONV = torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_convolution_pointwise")


@contextmanager
def plain_ops():
    """Within the block, no-grad forwards use the plain ops too (the authors' path: baselines, debugging)."""
    token = _FUSION_ENABLED.set(False)
    try:
        yield
    finally:
        _FUSION_ENABLED.reset(token)


def is_channels_last(tensor: Tensor) -> bool:
    return tensor.is_contiguous(memory_format=torch.channels_last) and not tensor.is_contiguous()


def _fusable(conv: nn.Module, x: Tensor, with_add: bool = False) -> bool:
    """Whether oneDNN can run the conv with its post-ops; a fused sum needs channels_last input (in NCHW torch
    falls back to an ``add_relu`` that has no bfloat16 kernel)."""
    return (
        _HAS_FUSED_CONV
        and _FUSION_ENABLED.get()
        and type(conv) is nn.Conv2d
        and (is_channels_last(x) or not with_add)
        and conv.padding_mode == "zeros"
        and not isinstance(conv.padding, str)
        and x.device.type == "cpu"
        and not torch.is_grad_enabled()
    )


def conv_relu(
    conv: nn.Conv2d,
    x: Tensor,
    weight: Tensor | None = None,
    bias: Tensor | None = None,
    add: Tensor | None = None,
) -> Tensor:
    """``relu(conv(x; weight, bias) + add)`` (``add`` optional; ``weight`` defaults to ``conv.weight`` and then
    ``bias`` to ``conv.bias``), fused into the convolution where :func:`_fusable` allows."""
    if weight is None:
        weight, bias = conv.weight, conv.bias
    if not _fusable(conv, x, with_add=add is not None):
        out = conv._conv_forward(x, weight, bias)
        return F.relu(out if add is None else out + add.to(out.dtype))
    dtype = torch.get_autocast_dtype("cpu") if torch.is_autocast_enabled("cpu") else x.dtype
    x, weight = x.to(dtype), weight.to(dtype)
    bias = None if bias is None else bias.to(dtype)
    geometry = (list(conv.padding), list(conv.stride), list(conv.dilation), conv.groups)
    unary = ("relu", [], "")
    if add is None:
        return torch.ops.mkldnn._convolution_pointwise(x, weight, bias, *geometry, *unary)
    return torch.ops.mkldnn._convolution_pointwise.binary(
        x, add.to(dtype), weight, bias, *geometry, "add", None, *unary
    )


def has_hooks(module: nn.Module) -> bool:
    """Whether calling ``module`` runs forward hooks (its own or global ones: accelerate's offloading, feature
    probes), which a fused call that bypasses ``module(x)`` would skip."""
    return bool(
        module._forward_hooks
        or module._forward_pre_hooks
        or module_state._global_forward_hooks
        or module_state._global_forward_pre_hooks
    )


def run_layers(layers: nn.Sequential, x: Tensor) -> Tensor:
    """``layers(x)``; without gradients or hooks, each plain conv followed by a ReLU is one fused call and other
    ReLUs run in place on the intermediate they follow (never on ``x`` itself)."""
    if not _FUSION_ENABLED.get() or torch.is_grad_enabled() or any(has_hooks(module) for module in (layers, *layers)):
        return layers(x)
    layers, fresh, index = list(layers), False, 0
    while index < len(layers):
        layer = layers[index]
        followed_by_relu = index + 1 < len(layers) and type(layers[index + 1]) is nn.ReLU
        if type(layer) is nn.Conv2d and followed_by_relu:
            x, index = conv_relu(layer, x), index + 2
        elif type(layer) is nn.ReLU and fresh:
            x, index = x.relu_(), index + 1
        else:
            x, index = layer(x), index + 1
        fresh = True
    return x
