"""Configuration of the parallel-adapter (PA) baseline of the MoSA paper as a PEFT method."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..base import GroupTargetingConfig


@dataclass
class ParallelConfig(GroupTargetingConfig):
    """
    This is the configuration class to store the configuration of a [`ParallelModel`].

    PA (the paper's "parallel adapter" baseline, the authors' ``parallelLayer_3x3``) puts a full-rank conv without
    bias, with the same kernel, stride and padding, in parallel with each chosen conv and adds its output:
    ``9 * C_in * C_out`` parameters per 3x3 conv.

    Args:
        groups (`list[str]`, *optional*):
            Module-group presets resolved from the model type, as for [`MoSAConfig`]: Y-Net ``"stage0"``..``"stage4"``,
            ``"encoder"``; Y-Net-Mod ``"scene"``, ``"agent"``, ``"fusion"``, ``"encoder"``. With neither `groups` nor
            `target_modules`, the whole encoder (the paper's setting).
        target_modules (`Union[list[str], str]`, *optional*):
            Conv names to adapt: a list (exact names or name suffixes) or a regex matched against the full name.
        exclude_modules (`Union[list[str], str]`, *optional*):
            Module names (list or regex) that are never adapted.
        modules_to_save (`list[str]`, *optional*):
            Modules made fully trainable and saved with the adapter.
        init_weights (`bool`, *optional*, defaults to `True`):
            `True`: the parallel conv starts at zero, so the model starts identical to the base; `False`: random
            (torch's conv init), for tests only.
        target_parameters (`list[str]`, *optional*):
            Not supported; it must stay `None` (PEFT's generic target matching reads it).
    """

    method_type = "PARALLEL"

    init_weights: bool = field(
        default=True, metadata={"help": "True: zero-initialised parallel conv (identity at init); False: random."}
    )

    def __post_init__(self):
        super().__post_init__()
        if not isinstance(self.init_weights, bool):
            raise TypeError(f"`init_weights` must be True or False, got {self.init_weights!r}.")
        if self.target_parameters is not None:
            raise ValueError("PA adapts modules, not parameters: leave `target_parameters` as None.")
