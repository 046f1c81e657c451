"""Fused CPU ops: conv + (add) + ReLU as one oneDNN call; a BCE-with-logits with one transcendental pass each way.

Map-sized elementwise passes, not the convolutions, are much of Y-Net's cost at whole-scene canvases: the ReLUs, the
skip-cache sums of a trajectory decode (``bench/bench_inference.py``), and in a training step the loss (torch's BCE
composite, about a sixth of a bf16 step at 256x256). oneDNN applies the ReLU and the sum as post-ops of the convolution
(``torch.ops.mkldnn._convolution_pointwise``, the op torch's inductor emits for the same pattern); with gradients,
:class:`_ConvReLU` keeps that forward and runs the convolution's own backward. In training, a decoder level's first conv
over ``cat(upsampled, skip[, maps])`` runs as one conv per part chained by the sum post-op (:func:`conv_cat_relu`), so
the concatenation is never written; there, in bf16, each partial sum rounds to bfloat16 before the next is added.
Y-Net-Mod's per-level ``cat(scene, motion)`` is written once in the model's layout with dense part gradients
(:func:`broadcast_cat`). In bf16, a decoder level's bilinear 2x upsampling and the 3x3 conv after it run as one
convolution of the low-resolution map with a sub-pixel kernel (:func:`upsample_conv`), so the upsampled map is never
written either. Adapter layers whose adapters fold into one convolution (MoSA ``kernel`` layout, parallel
adapters) are fused the same way. Where the fused op cannot run or must not (not CPU, a conv that is not a plain
``nn.Conv2d``, forward hooks, a build without oneDNN, bfloat16 on a CPU without native bfloat16, inside
:func:`plain_ops`), the same result is computed with the usual ops. In fp32 both give the same numbers to float
rounding; in bf16 the fused sum adds before rounding to bfloat16 (on the real benchmark, top-20 ADE moves by at most
0.003 px, FDE not at all). Double backward through a fused op is not supported.
"""

from __future__ import annotations

import functools
import itertools
from contextlib import contextmanager
from contextvars import ContextVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.autograd.function import once_differentiable
from torch.nn.modules import module as module_state

from ...precision import native_bf16


_FUSION_ENABLED = ContextVar("peft_motion_fusion_enabled", default=True)  # per thread / task, not process-wide
_HAS_FUSED_CONV = torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_convolution_pointwise")
# oneDNN's fused bfloat16 convolution needs the CPU's own bfloat16 support (AMX, AVX512-BF16 or AVX-NE-CONVERT);
# elsewhere (an AVX2-only CPU) it raises, and the plain ops compute bfloat16 without it.
_FUSED_DTYPES = (torch.float32, torch.bfloat16) if native_bf16("cpu") else (torch.float32,)


@contextmanager
def plain_ops():
    """Within the block, forwards use the plain ops (the authors' path: baselines, debugging, double backward)."""
    token = _FUSION_ENABLED.set(False)
    try:
        yield
    finally:
        _FUSION_ENABLED.reset(token)


def is_channels_last(tensor: Tensor) -> bool:
    return tensor.is_contiguous(memory_format=torch.channels_last) and not tensor.is_contiguous()


def _fusable(conv: nn.Module, x: Tensor, with_add: bool = False) -> bool:
    """Whether oneDNN can run the conv with its post-ops: on CPU, in a dtype it fuses there (:data:`_FUSED_DTYPES`);
    a fused sum needs channels_last input (in NCHW torch falls back to an ``add_relu`` that has no bfloat16 kernel)."""
    return (
        _HAS_FUSED_CONV
        and _FUSION_ENABLED.get()
        and type(conv) is nn.Conv2d
        and (is_channels_last(x) or not with_add)
        and conv.padding_mode == "zeros"
        and not isinstance(conv.padding, str)
        and x.device.type == "cpu"
        and compute_dtype(x) in _FUSED_DTYPES
    )


class _ConvReLU(torch.autograd.Function):
    """``relu(conv(x) + add)`` as one oneDNN call forward; backward masks the gradient with the saved output and
    runs the convolution's own backward (the same kernels autograd runs for the plain ops)."""

    @staticmethod
    def forward(ctx, x, weight, bias, add, geometry):
        if add is None:
            out = torch.ops.mkldnn._convolution_pointwise(x, weight, bias, *geometry, "relu", [], "")
        else:
            out = torch.ops.mkldnn._convolution_pointwise.binary(
                x, add, weight, bias, *geometry, "add", None, "relu", [], ""
            )
        ctx.save_for_backward(x, weight, out)
        ctx.geometry, ctx.has_bias, ctx.has_add = geometry, bias is not None, add is not None
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        x, weight, out = ctx.saved_tensors
        padding, stride, dilation, groups = ctx.geometry
        grad = torch.ops.aten.threshold_backward(grad.contiguous(memory_format=_layout(out)), out, 0)
        needs = ctx.needs_input_grad
        grad_x, grad_weight, grad_bias = torch.ops.aten.convolution_backward(
            grad,
            x,
            weight,
            [weight.shape[0]] if ctx.has_bias else None,
            stride,
            padding,
            dilation,
            False,
            [0, 0],
            groups,
            [needs[0], needs[1], needs[2] and ctx.has_bias],
        )
        return grad_x, grad_weight, grad_bias, grad if ctx.has_add and needs[3] else None, None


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
    (x, weight, bias, add), geometry = _fused_arguments(conv, x, x, weight, bias, add)
    return _ConvReLU.apply(x, weight, bias, add, geometry)


_AUTOCAST_CASTS = (torch.float32, torch.float16, torch.bfloat16)  # float64 stays float64 under autocast


def compute_dtype(like: Tensor) -> torch.dtype:
    """The dtype a convolution of ``like`` computes in: autocast's where it casts ``like`` (a floating tensor other
    than float64 on a device with autocast on), else ``like``'s."""
    device = like.device.type
    if device in ("cpu", "cuda") and torch.is_autocast_enabled(device) and like.dtype in _AUTOCAST_CASTS:
        return torch.get_autocast_dtype(device)
    return like.dtype


def _fused_arguments(conv: nn.Conv2d, like: Tensor, *tensors: Tensor | None) -> tuple[list, tuple]:
    """``tensors`` in the dtype the fused call computes in (:func:`compute_dtype`; None stays None), and
    ``conv``'s geometry as the oneDNN op takes it."""
    dtype = compute_dtype(like)
    cast = [None if tensor is None else tensor.to(dtype) for tensor in tensors]
    return cast, (list(conv.padding), list(conv.stride), list(conv.dilation), conv.groups)


class _ConvCatReLU(torch.autograd.Function):
    """``relu(conv(cat(parts, dim=1)))`` without the concatenation: one convolution per part over its columns of the
    kernel, chained by oneDNN's sum post-op, the ReLU on the last; backward runs each part's convolution backward."""

    @staticmethod
    def forward(ctx, weight, bias, geometry, *parts):
        weights = [
            w.contiguous(memory_format=torch.channels_last) for w in weight.split([p.shape[1] for p in parts], 1)
        ]
        out = torch.ops.mkldnn._convolution_pointwise(parts[-1], weights[-1], None, *geometry, "none", [], "")
        for index in range(len(parts) - 2, -1, -1):
            out = torch.ops.mkldnn._convolution_pointwise.binary(
                parts[index], out, weights[index], bias if index == 0 else None, *geometry, "add", None,
                "relu" if index == 0 else None, [], "",
            )  # fmt: skip
        ctx.save_for_backward(out, *parts, *weights)
        ctx.geometry, ctx.has_bias, ctx.n_parts = geometry, bias is not None, len(parts)
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        out, *saved = ctx.saved_tensors
        parts, weights = saved[: ctx.n_parts], saved[ctx.n_parts :]
        padding, stride, dilation, groups = ctx.geometry
        grad = torch.ops.aten.threshold_backward(grad.contiguous(memory_format=_layout(out)), out, 0)
        needs_weight, needs_bias, needs_parts = (
            ctx.needs_input_grad[0],
            ctx.needs_input_grad[1],
            ctx.needs_input_grad[3:],
        )
        grad_parts, grad_weights, grad_bias = [], [], None
        for index, (part, weight) in enumerate(zip(parts, weights)):
            with_bias = index == 0 and ctx.has_bias and needs_bias
            grad_part, grad_weight, part_grad_bias = torch.ops.aten.convolution_backward(
                grad, part, weight, [weight.shape[0]] if with_bias else None, stride, padding, dilation, False,
                [0, 0], groups, [needs_parts[index], needs_weight, with_bias],
            )  # fmt: skip
            grad_parts.append(grad_part)
            grad_weights.append(grad_weight)
            grad_bias = part_grad_bias if with_bias else grad_bias
        grad_weight = torch.cat(grad_weights, dim=1) if needs_weight else None
        return grad_weight, grad_bias, None, *grad_parts


def conv_cat_relu(conv: nn.Module, parts: list[Tensor]) -> Tensor:
    """``relu(layer(cat(parts, dim=1)))`` for a conv (or an adapter layer folding into one, :func:`_single_conv`),
    without materialising the concatenation where the fused ops can run (channels_last parts on CPU)."""
    single = None if has_hooks(conv) else _single_conv(conv)
    if single is None:
        return F.relu(conv(torch.cat(parts, dim=1)))
    conv, weight = single
    widest = max(parts, key=lambda part: part.shape[1])
    if (
        len(parts) < 2
        or not _fusable(conv, widest, with_add=True)
        or not all(is_channels_last(p) for p in parts if p.shape[1] > 1)
    ):
        return conv_relu(conv, torch.cat(parts, dim=1), weight, conv.bias)  # the conv + ReLU fusion alone
    (weight, bias, *parts), geometry = _fused_arguments(conv, parts[0], weight, conv.bias, *parts)
    return _ConvCatReLU.apply(weight, bias, geometry, *parts)


class _BroadcastCat(torch.autograd.Function):
    """``cat(parts, dim=1)`` with each part broadcast over the batch, written once in ``layout``; backward gives
    each part its gradient in that layout (summed over the batch where the part was broadcast)."""

    @staticmethod
    def forward(ctx, batch, layout, *parts):
        ends = list(itertools.accumulate(part.shape[1] for part in parts))
        like = parts[0]
        out = torch.empty(
            (batch, ends[-1], *like.shape[2:]), dtype=like.dtype, device=like.device, memory_format=layout
        )
        ctx.spans = [(end - part.shape[1], end, part.shape[0] != batch) for part, end in zip(parts, ends)]
        ctx.layout = layout
        for part, (start, end, _) in zip(parts, ctx.spans):
            out[:, start:end].copy_(part)
        return out

    @staticmethod
    def backward(ctx, grad):
        grads = []
        for start, end, broadcast in ctx.spans:
            part = grad[:, start:end]
            grads.append((_batch_sum(part) if broadcast else part).contiguous(memory_format=ctx.layout))
        return None, None, *grads


def _batch_sum(x: Tensor) -> Tensor:
    """``x.sum(0, keepdim=True)``, summed in ``x``'s memory order: over a channels_last channel slice, torch's own
    reduction is ~8x slower."""
    if x.ndim == 4 and x.stride(1) == 1 and x.shape[1] > 1:  # channels innermost (a slice is not contiguous)
        return x.permute(0, 2, 3, 1).sum(0, keepdim=True).permute(0, 3, 1, 2)
    return x.sum(0, keepdim=True)


def broadcast_cat(parts: list[Tensor], layout: torch.memory_format) -> Tensor:
    """``torch.cat([p.expand(batch, ...) for p in parts], dim=1)`` in ``layout``, where ``batch`` is the largest
    batch of ``parts`` (the others have batch 1: Y-Net-Mod's scene features beside each agent's motion features).

    ``torch.cat`` of an expanded part returns NCHW, which then costs a copy to channels_last, and the gradients of
    its parts are channel slices, which make autograd's sums with their other uses slow; here the output is written
    once in ``layout`` and each part's gradient is dense. Inside :func:`plain_ops`, the plain ``cat``."""
    batch = max(part.shape[0] for part in parts)
    if not _FUSION_ENABLED.get():
        return torch.cat([part.expand(batch, -1, -1, -1) for part in parts], dim=1).contiguous(memory_format=layout)
    dtype = functools.reduce(torch.promote_types, (part.dtype for part in parts))  # as torch.cat promotes
    return _BroadcastCat.apply(batch, layout, *(part.to(dtype) for part in parts))


_SUBPIXEL_MIN_PIXELS = 64 * 64  # input pixels; smaller maps keep the plain ops (whole bf16 steps, bench/README.md)
# Row s + 1 gives the upsampled sample 2i + s (s = -1..2) of a 1-D signal x as weights on x[i - 1], x[i], x[i + 1]
# (bilinear, scale 2, align_corners=False): a 3-tap kernel over the upsampled signal is, for output phase p, the
# 3-tap kernel ``w @ _UPSAMPLE_TAPS[p : p + 3]`` over the low-resolution one.
_UPSAMPLE_TAPS = ((0.75, 0.25, 0.0), (0.25, 0.75, 0.0), (0.0, 0.75, 0.25), (0.0, 0.25, 0.75))


def _subpixel_kernel(weight: Tensor) -> Tensor:
    """``(4 * out, in, 3, 3)`` kernel over the low-resolution map for the 3x3 ``weight`` over its 2x bilinear
    upsampling: output phase (dy, dx) in channels ``(2 * dy + dx) * out ...``, computed in ``weight``'s dtype."""
    taps = weight.new_tensor(_UPSAMPLE_TAPS)
    phase_taps = torch.stack([taps[0:3], taps[1:4]])  # (phase, kernel tap, low-resolution tap)
    with torch.autocast(weight.device.type, enabled=False):
        kernel = torch.einsum("ocab,yaj,xbk->yxocjk", weight, phase_taps, phase_taps)
    return kernel.reshape(4 * weight.shape[0], *weight.shape[1:])


# The output's border ring, two pixels wide (rows, columns), where the zero padding of the upsampled map makes the
# sub-pixel kernel wrong, and the band of the input, two pixels wide, that each side of the ring is computed from.
_RING = (
    (slice(0, 2), slice(None)),
    (slice(-2, None), slice(None)),
    (slice(2, -2), slice(0, 2)),
    (slice(2, -2), slice(-2, None)),
)
_RING_SOURCE = (
    (slice(0, 2), slice(None)),
    (slice(-2, None), slice(None)),
    (slice(None), slice(0, 2)),
    (slice(None), slice(-2, None)),
)


def _upsample2x(x: Tensor) -> Tensor:
    """Y-Net's decoder upsampling, as the authors' code does it."""
    return F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)


def _ring_bands(sources: list[Tensor], weight: Tensor, bias: Tensor | None) -> list[Tensor]:
    """The sides of the output's ring, computed the plain way from their ``sources`` (the bands of the input at
    :data:`_RING_SOURCE`), in their dtype with autocast off."""
    with torch.autocast(weight.device.type, enabled=False):
        return [
            F.conv2d(_upsample2x(source), weight, bias, padding=1)[:, :, rows, cols]
            for source, (rows, cols) in zip(sources, _RING)
        ]


def _ring_sources(x: Tensor) -> list[Tensor]:
    return [x[:, :, rows, cols] for rows, cols in _RING_SOURCE]


def _phases_of(full: Tensor) -> Tensor:
    """A ``(B, C, 2H, 2W)`` map viewed as ``(B, dy, dx, C, H, W)``: its sub-pixel phases."""
    return full.unflatten(2, (-1, 2)).unflatten(4, (-1, 2)).permute(0, 3, 5, 1, 2, 4)


class _SubpixelConv(torch.autograd.Function):
    """``conv3x3(upsample2x(x))``: the interior as one convolution of ``x`` with the sub-pixel kernel, its phases
    interleaved into the output, the border ring from :func:`_ring_bands`. Backward runs the convolution's backward
    over the de-interleaved gradient and adds the bands' input gradient into it in place."""

    @staticmethod
    def forward(ctx, x, kernel, kernel_bias, weight, bias):
        y = torch.ops.aten.convolution(x, kernel, kernel_bias, [1, 1], [1, 1], [1, 1], False, [0, 0], 1)
        out = torch.empty(
            (x.shape[0], weight.shape[0], 2 * x.shape[2], 2 * x.shape[3]),
            dtype=y.dtype,
            device=y.device,
            memory_format=_layout(x),
        )
        _phases_of(out).copy_(y.unflatten(1, (2, 2, weight.shape[0])))
        for (rows, cols), band in zip(_RING, _ring_bands(_ring_sources(x), weight, bias)):
            out[:, :, rows, cols] = band
        ctx.save_for_backward(x, kernel, weight, bias)
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        x, kernel, weight, bias = ctx.saved_tensors
        needs_x, needs_kernel, needs_kernel_bias, needs_weight, needs_bias = ctx.needs_input_grad
        grad_y = torch.empty(
            (x.shape[0], kernel.shape[0], *x.shape[2:]), dtype=grad.dtype, device=grad.device, memory_format=_layout(x)
        )
        grad_y.unflatten(1, (2, 2, weight.shape[0])).copy_(_phases_of(grad))
        for edge in (0, -1):  # those outputs are the ring's; basic indexing: a fill, not an index_put
            grad_y[:, :, edge] = 0
            grad_y[:, :, :, edge] = 0
        grad_x, grad_kernel, grad_kernel_bias = torch.ops.aten.convolution_backward(
            grad_y, x, kernel, None if bias is None else [kernel.shape[0]], [1, 1], [1, 1], [1, 1], False, [0, 0],
            1, [needs_x, needs_kernel, needs_kernel_bias],
        )  # fmt: skip
        sources = [source.detach().requires_grad_(needs_x) for source in _ring_sources(x)]
        weight_ = weight.detach().requires_grad_(needs_weight)
        bias_ = None if bias is None else bias.detach().requires_grad_(needs_bias)
        wanted = [t for t in (*sources, weight_, bias_) if t is not None and t.requires_grad]
        grad_weight = grad_bias = None
        if wanted:
            with torch.enable_grad():
                bands = _ring_bands(sources, weight_, bias_)
            found = iter(torch.autograd.grad(bands, wanted, [grad[:, :, rows, cols] for rows, cols in _RING]))
            if needs_x:
                for rows, cols in _RING_SOURCE:
                    grad_x[:, :, rows, cols] += next(found)
            grad_weight = next(found) if weight_.requires_grad else None
            grad_bias = next(found) if bias_ is not None and bias_.requires_grad else None
        return grad_x, grad_kernel, grad_kernel_bias, grad_weight, grad_bias


def upsample_conv(layer: nn.Module, x: Tensor) -> Tensor:
    """``layer(F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False))`` for a 3x3 conv (or an
    adapter layer folding into one): Y-Net's decoder step up.

    In bfloat16 on CPU, from ``x`` of :data:`_SUBPIXEL_MIN_PIXELS` up, it runs as :func:`subpixel_upsample_conv`,
    which never writes the upsampled map. In float32 the plain ops stay (the sub-pixel step measured 1.05-1.15x
    slower there: the fp32 convolutions are compute-bound), and so do small maps, where its extra calls cost more
    than the passes it saves."""
    single = None if has_hooks(layer) else _single_conv(layer)
    if (
        single is None
        or not _fusable(single[0], x)
        or not _is_plain_3x3(single[0])
        or x.shape[2] * x.shape[3] < _SUBPIXEL_MIN_PIXELS
        or compute_dtype(x) != torch.bfloat16
    ):
        return layer(_upsample2x(x))
    return subpixel_upsample_conv(*single, x)


def subpixel_upsample_conv(conv: nn.Conv2d, weight: Tensor, x: Tensor) -> Tensor:
    """``conv`` (3x3, stride 1, padding 1; its kernel replaced by ``weight``) over the 2x bilinear upsampling of ``x``
    (``align_corners=False``), as one convolution of ``x`` with the sub-pixel kernel (:func:`_subpixel_kernel`) and
    the output's border ring computed the plain way on bands of ``x`` two pixels wide (``x`` at least 2x2). The same
    values to float rounding: the interpolation weights fold into the kernel before it rounds to the compute dtype,
    where the plain ops round the upsampled map."""
    if min(x.shape[2:]) < 2 or not _is_plain_3x3(conv):
        raise ValueError(
            f"subpixel_upsample_conv: needs a 3x3 conv with stride 1 and zero padding 1 (got kernel "
            f"{conv.kernel_size}, stride {conv.stride}, padding {conv.padding} {conv.padding_mode!r}) and a map of at "
            f"least 2x2 (got {tuple(x.shape[2:])})"
        )
    kernel = _subpixel_kernel(weight).contiguous(memory_format=_layout(x))
    kernel_bias = None if conv.bias is None else conv.bias.repeat(4)
    (x, kernel, kernel_bias, weight, bias), _ = _fused_arguments(conv, x, x, kernel, kernel_bias, weight, conv.bias)
    return _SubpixelConv.apply(x, kernel, kernel_bias, weight, bias)


def _is_plain_3x3(conv: nn.Conv2d) -> bool:
    return (
        conv.padding_mode == "zeros"
        and conv.kernel_size == (3, 3)
        and tuple(conv.padding) == (1, 1)
        and conv.stride == (1, 1)
        and conv.dilation == (1, 1)
        and conv.groups == 1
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


def _single_conv(layer: nn.Module) -> tuple[nn.Conv2d, Tensor] | None:
    """``(conv, weight)`` when ``layer`` computes one plain convolution: itself, or an adapter layer whose
    adapters fold into the weight (``single_conv`` of :class:`~peft_motion.tuners.base.AdditiveTunerLayer`)."""
    if type(layer) is nn.Conv2d:
        return layer, layer.weight
    single_conv = getattr(layer, "single_conv", None)
    found = single_conv() if callable(single_conv) else None
    return None if found is None or has_hooks(found[0]) else found


def run_layers(layers: nn.Sequential, x: Tensor) -> Tensor:
    """``layers(x)``; without hooks, each conv followed by a ReLU (a plain one, or an adapter layer folding into one)
    is one fused call, and without gradients other ReLUs run in place on the intermediate they follow (never on
    ``x`` itself)."""
    if not _FUSION_ENABLED.get() or any(has_hooks(module) for module in (layers, *layers)):
        return layers(x)
    layers, fresh, index = list(layers), False, 0
    while index < len(layers):
        layer = layers[index]
        followed_by_relu = index + 1 < len(layers) and type(layers[index + 1]) is nn.ReLU
        conv = _single_conv(layer) if followed_by_relu else None
        if conv is not None:
            x, index = conv_relu(conv[0], x, conv[1], conv[0].bias), index + 2
        elif type(layer) is nn.ReLU and fresh and not torch.is_grad_enabled():
            x, index = x.relu_(), index + 1
        else:
            x, index = layer(x), index + 1
        fresh = True
    return x


def _layout(tensor: Tensor) -> torch.memory_format:
    return torch.channels_last if is_channels_last(tensor) else torch.contiguous_format


def _dot(a: Tensor, b: Tensor) -> Tensor:
    """``(a * b).sum()`` in one pass where both share a dense layout."""
    if a.is_contiguous() and b.is_contiguous():
        return torch.dot(a.view(-1), b.view(-1))
    if a.ndim == 4 and is_channels_last(a) and is_channels_last(b):
        return torch.dot(a.permute(0, 2, 3, 1).reshape(-1), b.permute(0, 2, 3, 1).reshape(-1))
    return (a * b).sum()


class _BCEWithLogitsMean(torch.autograd.Function):
    """``mean(softplus(x) - x * y)``, which is ``F.binary_cross_entropy_with_logits(x, y)``: one transcendental pass
    forward (softplus) and one backward (sigmoid), where torch's composite takes several map-sized passes."""

    @staticmethod
    def forward(ctx, logits, targets):
        ctx.save_for_backward(logits, targets)
        return (F.softplus(logits).sum() - _dot(logits, targets)) / logits.numel()

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        logits, targets = ctx.saved_tensors
        return torch.sigmoid(logits).sub_(targets).mul_(grad / logits.numel()), None


def bce_with_logits(logits: Tensor, targets: Tensor) -> Tensor:
    """Mean binary cross-entropy of ``logits`` against ``targets`` (same shape and dtype), as
    ``F.binary_cross_entropy_with_logits`` with its defaults, in fewer passes over the maps."""
    if logits.shape != targets.shape or logits.dtype != targets.dtype:
        raise ValueError(
            f"bce_with_logits: logits {tuple(logits.shape)} {logits.dtype} and targets {tuple(targets.shape)} "
            f"{targets.dtype} must have the same shape and dtype"
        )
    if not _FUSION_ENABLED.get() or targets.requires_grad:  # the fused backward gives no gradient to the targets
        return F.binary_cross_entropy_with_logits(logits, targets)
    return _BCEWithLogitsMean.apply(logits, targets)
