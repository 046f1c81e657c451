"""Numeric precision of the convolutions: ``fp32``, or ``bf16`` autocast (CPU AMX / AVX512-BF16, or CUDA).

Only the convolutions (and matmuls) run in bfloat16 under ``torch.autocast``; weights, optimiser state and
gradients stay float32. The parts where rounding matters are computed from float32 logits outside the
autocast region: the BCE loss, softmax / softargmax, the goal probabilities that are sampled, TTST's k-means.
``auto`` picks ``bf16`` where the device has native bfloat16 arithmetic and ``fp32`` elsewhere. An explicit ``bf16``
where it has none (an AVX2-only CPU) still runs, by emulation, and warns: in one check on an AVX2 AMD EPYC a 3x3
conv (64 channels, 96x96, batch 10, one thread) took 10.6x its fp32 time.
"""

from __future__ import annotations

import contextlib
import functools

import torch

from peft_motion.output import warn


__all__ = ["PRECISIONS", "autocast", "check_precision", "native_bf16", "resolve_precision", "run_precision"]

PRECISIONS = ("fp32", "bf16", "auto")


def check_precision(precision: str) -> str:
    if precision not in PRECISIONS:
        raise ValueError(f"precision: expected one of {PRECISIONS}, got {precision!r}")
    return precision


@functools.cache
def native_bf16(device_type: str = "cpu") -> bool:
    """Whether ``device_type`` computes bfloat16 natively (CPU: oneDNN's AMX / AVX512-BF16 check; asked once)."""
    if device_type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if device_type == "cpu":
        return bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())
    return False


def resolve_precision(precision: str, device_type: str = "cpu") -> str:
    """``fp32`` or ``bf16``: ``auto`` becomes ``bf16`` where :func:`native_bf16` holds (an explicit ``bf16`` where
    it does not warns: emulated, it is slower than ``fp32``)."""
    if check_precision(precision) == "auto":
        return "bf16" if native_bf16(device_type) else "fp32"
    if precision == "bf16" and not native_bf16(device_type):
        _warn_emulated_bf16(device_type)
    return precision


@functools.cache
def _warn_emulated_bf16(device_type: str) -> None:
    """Once per process and device: every forward under ``autocast`` resolves its precision again."""
    warn(
        f"precision bf16: this {device_type} has no native bfloat16 (CPU: AMX or AVX512-BF16), so it is emulated, "
        "about 10x slower than fp32; set precision: auto or fp32 (a benchmark: --set precision=fp32, whose rows "
        "then make a table of their own)"
    )


def run_precision(precision: str) -> str:
    """What ``precision`` computes in here, on the device a run uses (CUDA where available, else the CPU): the
    value a result is keyed by, so that ``auto`` runs of two machines never mix."""
    return resolve_precision(precision, "cuda" if torch.cuda.is_available() else "cpu")


def autocast(precision: str | None, device_type: str = "cpu"):
    """A ``torch.autocast`` context for ``bf16`` (``auto`` resolved on ``device_type``); a no-op for ``fp32``/None."""
    if precision is None or resolve_precision(precision, device_type) == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type=device_type, dtype=torch.bfloat16)
