"""Numeric precision of the convolutions: ``fp32``, or ``bf16`` autocast (CPU AMX / AVX512-BF16, or CUDA).

Only the convolutions (and matmuls) run in bfloat16 under ``torch.autocast``; weights, optimiser state and
gradients stay float32. The parts where rounding matters are computed from float32 logits outside the
autocast region: the BCE loss, softmax / softargmax, the goal probabilities that are sampled, TTST's k-means.
``auto`` picks ``bf16`` where the device has native bfloat16 arithmetic and ``fp32`` elsewhere.
"""

from __future__ import annotations

import contextlib

import torch


__all__ = ["PRECISIONS", "autocast", "check_precision", "native_bf16", "resolve_precision"]

PRECISIONS = ("fp32", "bf16", "auto")


def check_precision(precision: str) -> str:
    if precision not in PRECISIONS:
        raise ValueError(f"precision: expected one of {PRECISIONS}, got {precision!r}")
    return precision


def native_bf16(device_type: str = "cpu") -> bool:
    """Whether ``device_type`` computes bfloat16 natively (CPU: oneDNN's AMX / AVX512-BF16 check)."""
    if device_type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if device_type == "cpu":
        return bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())
    return False


def resolve_precision(precision: str, device_type: str = "cpu") -> str:
    """``fp32`` or ``bf16``: ``auto`` becomes ``bf16`` where :func:`native_bf16` holds."""
    if check_precision(precision) == "auto":
        return "bf16" if native_bf16(device_type) else "fp32"
    return precision


def autocast(precision: str | None, device_type: str = "cpu"):
    """A ``torch.autocast`` context for ``bf16`` (``auto`` resolved on ``device_type``); a no-op for ``fp32``/None."""
    if precision is None or resolve_precision(precision, device_type) == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type=device_type, dtype=torch.bfloat16)
