"""Module-group presets: names such as ``"agent"`` or ``"stage0"`` turned into the modules they cover.

A group is a regex over module names; it covers the matching modules and everything below them. The family of a
model comes from its config's ``model_type`` (``"ynet"``, ``"ynet_mod"``) or, for models without one, from a timm
``VisionTransformer`` found in it (``"vit"``). Groups with ``{N}`` in their name are parametric (``"stage{N}"`` is
``"stage0"``, ``"stage1"``, ...).

Used by the PEFT methods (adaptable layers inside the groups) and by module-level tuning in
:func:`peft_motion.prepare_for_adaptation` (whole modules).
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence

from peft.tuners.tuners_utils import BaseTunerLayer
from peft.utils.other import AuxiliaryTrainingWrapper
from torch import nn


GROUP_PATTERNS: dict[str, dict[str, str]] = {
    "ynet": {
        "stage{N}": r"encoder\.stages\.{N}",
        "encoder": r"encoder",
    },
    "ynet_mod": {
        "scene": r"encoder\.scene_stages",
        "agent": r"encoder\.motion_stages",
        "fusion": r"encoder\.fusion_stages",
        "encoder": r"encoder",
    },
    "vit": {
        "attention_qv": r"blocks\.\d+\.attn\.qkv",
        "mlp": r"blocks\.\d+\.mlp",
        "blocks.{N}": r"blocks\.{N}",
    },
}

#: groups used when neither ``groups`` nor ``target_modules`` is given (the paper's settings)
DEFAULT_GROUPS: dict[str, list[str]] = {"ynet": ["encoder"], "ynet_mod": ["encoder"], "vit": ["attention_qv"]}


#: the disjoint groups that partition each family's adaptable modules: what automatic selection chooses among
SELECTABLE_GROUPS: dict[str, list[str]] = {
    "ynet": ["stage{N}"],
    "ynet_mod": ["scene", "agent", "fusion"],
    "vit": ["blocks.{N}"],
}


def model_family(model: nn.Module, model_config: dict | None = None) -> tuple[str | None, str]:
    """Return ``(family, prefix)``: the preset family of ``model`` and the dotted path its presets live under."""
    if model_config is None:
        config = getattr(model, "config", None)
        model_config = config.to_dict() if hasattr(config, "to_dict") else {}
    model_type = model_config.get("model_type")
    if model_type in GROUP_PATTERNS:
        return model_type, ""
    try:
        from timm.models.vision_transformer import VisionTransformer
    except Exception:  # noqa: BLE001 -- timm missing or broken (a CUDA torchvision on a CPU torch raises RuntimeError)
        return None, ""
    for name, module in model.named_modules():
        if isinstance(module, VisionTransformer):
            return "vit", f"{name}." if name else ""
    return None, ""


def iter_adaptable_layers(model: nn.Module, layer_types: tuple[type, ...]) -> Iterator[tuple[str, nn.Module]]:
    """Yield ``(name, layer)`` for layers of ``layer_types``; PEFT wrappers count as the layer they wrap."""
    wrapper_prefixes: list[str] = []
    for name, module in model.named_modules():
        if any(name.startswith(prefix) for prefix in wrapper_prefixes):
            continue
        if isinstance(module, (BaseTunerLayer, AuxiliaryTrainingWrapper)):
            wrapper_prefixes.append(f"{name}.")
            module = module.get_base_layer() if isinstance(module, BaseTunerLayer) else None
        if isinstance(module, layer_types):
            yield name, module


def _group_regex(family: str, prefix: str, group: str) -> str | None:
    for key, pattern in GROUP_PATTERNS[family].items():
        key_regex = re.escape(key).replace(re.escape("{N}"), r"(\d+)")
        match = re.fullmatch(key_regex, group)
        if match:
            if match.groups():
                pattern = pattern.replace("{N}", match.group(1))
            return re.escape(prefix) + pattern
    return None


def valid_groups(
    model: nn.Module, family: str, prefix: str, layer_types: tuple[type, ...], keys: Sequence[str] | None = None
) -> list[str]:
    """The group names of ``family`` (or only its ``keys``), parametric ones expanded to the indices that exist in
    ``model``."""
    names = [name for name, _ in iter_adaptable_layers(model, layer_types)]
    groups = []
    for key in GROUP_PATTERNS[family] if keys is None else keys:
        pattern = GROUP_PATTERNS[family][key]
        if "{N}" not in key:
            groups.append(key)
            continue
        index_regex = re.compile(re.escape(prefix) + pattern.replace("{N}", r"(\d+)") + r"(?:\..+)?")
        indices = sorted({int(m.group(1)) for m in map(index_regex.fullmatch, names) if m})
        groups.extend(key.replace("{N}", str(i)) for i in indices)
    return groups


def _family_or_raise(model: nn.Module, model_config: dict | None) -> tuple[str, str]:
    family, prefix = model_family(model, model_config)
    if family is None:
        model_type = (model_config or {}).get("model_type", "custom")
        raise ValueError(
            f"Module groups are defined for Y-Net ('ynet'), Y-Net-Mod ('ynet_mod') and timm VisionTransformer models; "
            f"this {type(model).__name__} (model_type {model_type!r}) is none of them: pass `target_modules` instead."
        )
    return family, prefix


def _check_group(model, family, prefix, group, layer_types) -> str:
    regex = _group_regex(family, prefix, group)
    if regex is None:
        valid = ", ".join(valid_groups(model, family, prefix, layer_types))
        raise ValueError(f"Unknown group {group!r} for model type {family!r}; valid groups: {valid}.")
    return regex


def resolve_groups(
    model: nn.Module,
    model_config: dict | None,
    groups: Sequence[str] | None,
    layer_types: tuple[type, ...],
) -> tuple[list[str], list[str]]:
    """Return ``(layer names, groups)``: the adaptable layers covered by ``groups`` (default: the family's defaults).

    Raises ``ValueError`` for an unknown group (listing the valid ones) and for a group that covers no layer.
    """
    family, prefix = _family_or_raise(model, model_config)
    groups = list(groups) if groups is not None else list(DEFAULT_GROUPS[family])
    layer_names = [name for name, _ in iter_adaptable_layers(model, layer_types)]
    selected: dict[str, None] = {}
    for group in groups:
        regex = re.compile(_check_group(model, family, prefix, group, layer_types) + r"(?:\..+)?")
        matched = [name for name in layer_names if regex.fullmatch(name)]
        if not matched:
            kinds = "/".join(t.__name__ for t in layer_types)
            raise ValueError(
                f"Group {group!r} covers no {kinds} layer of this {family!r} model; valid groups: "
                f"{', '.join(valid_groups(model, family, prefix, layer_types))}."
            )
        selected.update(dict.fromkeys(matched))
    return [name for name in layer_names if name in selected], groups


def resolve_group_modules(model: nn.Module, groups: Sequence[str]) -> list[str]:
    """Return the names of the modules that ``groups`` cover as a whole (for module-level fine-tuning)."""
    family, prefix = _family_or_raise(model, None)
    names = [name for name, _ in model.named_modules() if name]
    selected: list[str] = []
    for group in groups:
        regex = re.compile(_check_group(model, family, prefix, group, (nn.Conv2d, nn.Linear)))
        matched = [name for name in names if regex.fullmatch(name)]
        if not matched:
            raise ValueError(f"Group {group!r} covers no module of this {family!r} model.")
        selected.extend(name for name in matched if name not in selected)
    return selected


def selectable_groups(model: nn.Module, layer_types: tuple[type, ...]) -> list[str]:
    """The :data:`SELECTABLE_GROUPS` of ``model``'s family, parametric ones expanded to the indices it has.

    Raises ``ValueError`` naming the families that declare groups when ``model`` belongs to none of them.
    """
    family, prefix = model_family(model)
    if family is None:
        declared = "; ".join(f"{name}: {', '.join(keys)}" for name, keys in SELECTABLE_GROUPS.items())
        raise ValueError(
            f"This {type(model).__name__} declares no module groups to select from (groups are declared per model "
            f"family in peft_motion.tuners.mosa.presets: {declared}); choose `target_modules` by hand or add its "
            "family to GROUP_PATTERNS and SELECTABLE_GROUPS."
        )
    return valid_groups(model, family, prefix, layer_types, SELECTABLE_GROUPS[family])
