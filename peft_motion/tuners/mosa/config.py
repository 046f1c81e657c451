"""Configuration of MoSA (motion style adapters, Kothari et al., CoRL 2022) as a PEFT method."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from ..base import GroupTargetingConfig


CONV_LAYOUTS = ("kernel", "factorized")
QKV_PARTS = ("q", "k", "v")


@dataclass
class MoSAConfig(GroupTargetingConfig):
    """
    This is the configuration class to store the configuration of a [`MoSAModel`].

    MoSA adds a trainable low-rank update ``B @ A`` to frozen layers of a pretrained motion forecaster. With the
    default settings it reproduces the authors' adapters (loralib 0.1.1 ``Conv2d``), so their checkpoints load.

    Paper: https://arxiv.org/abs/2208.11168.

    Args:
        r (`int`, *optional*, defaults to `1`):
            Rank of the update. The authors use 1 for Y-Net (all nine encoder convs), 2-3 for Y-Net-Mod and 8 for the
            ViT. In the kernel layout the kernel-shaped update has matrix rank up to ``r * k``.
        mosa_alpha (`float`, *optional*, defaults to `None`):
            The update is scaled by ``mosa_alpha / r``. `None` means ``mosa_alpha = 1``, the authors' scaling ``1/r``.
        mosa_dropout (`float`, *optional*, defaults to `0.0`):
            Dropout on the adapter's input, in [0, 1). 0 lets the kernel layout fold the update into one conv.
        groups (`list[str]`, *optional*):
            Module-group presets resolved from the model type: Y-Net ``"stage0"``..``"stage4"``, ``"encoder"``;
            Y-Net-Mod ``"scene"``, ``"agent"``, ``"fusion"``, ``"encoder"`` (any combination, e.g.
            ``["scene", "fusion"]``); timm ``VisionTransformer`` ``"attention_qv"``, ``"mlp"``, ``"blocks.N"``. The
            covered layers are added to `target_modules`. With neither `groups` nor `target_modules`, the default
            is ``["encoder"]`` for Y-Net models and ``["attention_qv"]`` for a ViT. To choose them from the target
            windows, run :func:`peft_motion.select_groups` and pass its ``groups`` (``"auto"`` is refused: a config
            holds no data to select with).
        target_modules (`Union[list[str], str]`, *optional*):
            Module names to adapt: a list (exact names or name suffixes) or a regex matched against the full name.
        exclude_modules (`Union[list[str], str]`, *optional*):
            Module names (list or regex) that are never adapted.
        modules_to_save (`list[str]`, *optional*):
            Modules made fully trainable and saved with the adapter, e.g. a prediction head. Names match as suffixes,
            so prefer full dotted names.
        init_weights (`bool` or `"gaussian"`, *optional*, defaults to `True`):
            `True`: A kaiming-uniform (a=sqrt(5), as loralib) and B zero, so the model starts identical to the base.
            `"gaussian"`: A ~ N(0, 1/r) (the paper's description), B zero. `False`: B random as well, so the
            adapter is not a no-op (for tests only).
        bias (`str`, *optional*, defaults to `"none"`):
            Which biases to train and save: ``"none"``, ``"all"`` (every bias of the model, the authors' ViT setting)
            or ``"mosa_only"`` (the biases of the adapted layers). Disabling the adapter does not undo trained biases.
        conv_layout (`str`, *optional*, defaults to `"kernel"`):
            How a ``k x k`` Conv2d is adapted. ``"kernel"`` (the authors' layout, what the paper measured): A has
            shape ``(r*k, C_in*k)``, B ``(C_out*k, r*k)`` and the update is ``(B @ A).view(C_out, C_in, k, k)``, i.e.
            ``9*r*(C_in + C_out)`` parameters for a 3x3 conv; square kernels only. ``"factorized"`` (PEFT LoRA's
            layout): a ``k x k`` conv down to r channels, then a 1x1 conv up, ``r*(C_in*k*k + C_out)`` parameters.
        qkv_parts (`tuple[str, ...]`, *optional*, defaults to `("q", "v")`):
            For fused attention projections (Linear layers named ``qkv`` whose output is ``[q | k | v]``, as in timm),
            the parts that get their own rank-r update, as loralib's ``MergedLinear``; the others stay frozen. `None`
            adapts the fused layer as one plain Linear.
        target_parameters (`list[str]`, *optional*):
            Not supported by MoSA; it must stay `None` (PEFT's generic target matching reads it).
    """

    method_type = "MOSA"

    r: int = field(default=1, metadata={"help": "Rank of the update; the authors use 1 for Y-Net, 8 for the ViT."})
    mosa_alpha: float | None = field(
        default=None,
        metadata={"help": "Scaling numerator: the update is scaled by mosa_alpha / r; None means 1 (authors' 1/r)."},
    )
    mosa_dropout: float = field(default=0.0, metadata={"help": "Dropout on the adapter input, in [0, 1)."})
    init_weights: bool | Literal["gaussian"] = field(
        default=True,
        metadata={
            "help": (
                "True: A kaiming-uniform (loralib), B zero (identity at init); 'gaussian': A ~ N(0, 1/r), B zero; "
                "False: B random too (tests only)."
            )
        },
    )
    bias: Literal["none", "all", "mosa_only"] = field(
        default="none", metadata={"help": "Biases to train and save: 'none', 'all' or 'mosa_only'."}
    )
    conv_layout: Literal["kernel", "factorized"] = field(
        default="kernel",
        metadata={
            "help": (
                "'kernel': authors' loralib layout, A (r*k, C_in*k), B (C_out*k, r*k) reshaped to the kernel; "
                "'factorized': k x k conv to r channels, then 1x1 conv up."
            )
        },
    )
    qkv_parts: tuple[str, ...] | None = field(
        default=("q", "v"),
        metadata={"help": "Parts of a fused qkv Linear that get an update (subset of q, k, v); None: whole layer."},
    )

    def __post_init__(self):
        super().__post_init__()
        if isinstance(self.r, bool) or not isinstance(self.r, int) or self.r <= 0:
            raise ValueError(f"`r` must be a positive integer (the adapter rank, e.g. 1 or 3), got {self.r!r}.")
        if self.mosa_alpha is not None and not self.mosa_alpha > 0:
            raise ValueError(
                f"`mosa_alpha` must be > 0, or None for the authors' scaling 1/r; got {self.mosa_alpha!r}."
            )
        if not 0.0 <= self.mosa_dropout < 1.0:
            raise ValueError(f"`mosa_dropout` must be in [0, 1), got {self.mosa_dropout!r}.")
        if self.init_weights not in (True, False, "gaussian"):
            raise ValueError(f"`init_weights` must be True, False or 'gaussian', got {self.init_weights!r}.")
        if self.bias not in ("none", "all", "mosa_only"):
            raise ValueError(f"`bias` must be 'none', 'all' or 'mosa_only', got {self.bias!r}.")
        if self.conv_layout not in CONV_LAYOUTS:
            raise ValueError(f"`conv_layout` must be one of {CONV_LAYOUTS}, got {self.conv_layout!r}.")
        if self.target_parameters is not None:
            raise ValueError("MoSA adapts modules, not parameters: leave `target_parameters` as None.")
        if self.qkv_parts is not None:
            parts = (self.qkv_parts,) if isinstance(self.qkv_parts, str) else tuple(self.qkv_parts)
            if not parts or len(set(parts)) != len(parts) or not set(parts) <= set(QKV_PARTS):
                raise ValueError(
                    f"`qkv_parts` must be a non-empty subset of {QKV_PARTS} without repeats (or None to adapt fused "
                    f"qkv layers whole), got {self.qkv_parts!r}."
                )
            self.qkv_parts = tuple(p for p in QKV_PARTS if p in parts)

    @property
    def scaling(self) -> float:
        """The factor the update ``B @ A`` is multiplied by."""
        return (1.0 if self.mosa_alpha is None else self.mosa_alpha) / self.r
