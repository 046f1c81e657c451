"""The paper's adaptation methods in one call, and the authors' checkpoints and adapters as PEFT models.

- :func:`prepare_for_adaptation` freezes / wraps a model for one of the methods compared in the paper: MoSA, full
  fine-tuning (FT), encoder tuning (ET), the parallel adapter (PA), normalization-layer tuning, bias tuning, head
  tuning and module-level tuning (whole Y-Net-Mod groups). It returns the model and an :class:`AdaptationSummary`.
- :func:`load_official` builds a ``YNet``/``YNetMod`` from the authors' pretrained checkpoint and, optionally, a
  ``PeftModel`` from their saved adapter (loralib ``lora_A``/``lora_B`` keys for MoSA, ``parallel_layer.weight`` for
  PA) whose outputs equal the authors' model.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import torch
from peft import get_peft_model, set_peft_model_state_dict
from torch import nn

from .tuners import MoSAConfig, ParallelConfig
from .tuners.base import PEFT_MODEL_PREFIX
from .tuners.mosa.layer import Conv2d as MoSAConv2d
from .tuners.mosa.presets import resolve_group_modules
from .tuners.parallel.layer import Conv2d as ParallelConv2d


METHODS = ("mosa", "full", "encoder", "parallel", "norm", "bias", "head", "module")
_NORM_TYPES = (nn.modules.batchnorm._NormBase, nn.LayerNorm, nn.GroupNorm)
_HEAD_NAMES = ("head", "predictor")


@dataclass
class AdaptationSummary:
    """What :func:`prepare_for_adaptation` made trainable."""

    method: str
    trainable: int
    total: int
    modules: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        share = 100.0 * self.trainable / max(self.total, 1)
        shown = ", ".join(self.modules[:4]) + (
            f", ... ({len(self.modules) - 4} more)" if len(self.modules) > 4 else ""
        )
        return (
            f"{self.method}: trainable {self.trainable:,} / {self.total:,} parameters ({share:.2f}%) "
            f"in {len(self.modules)} modules [{shown}]"
        )


def _freeze_all_but(model: nn.Module, module_names: list[str], extra_params: tuple[str, ...] = ()) -> None:
    """Make trainable exactly the parameters under ``module_names`` plus the named parameters ``extra_params``."""
    prefixes = tuple(f"{name}." for name in module_names)
    for name, param in model.named_parameters():
        param.requires_grad_(name.startswith(prefixes) or name in extra_params)


def _head_modules(model: nn.Module) -> list[str]:
    classifier = model.get_classifier() if hasattr(model, "get_classifier") else None
    names = [
        name
        for name, module in model.named_modules()
        if (module is classifier) or (classifier is None and name.rsplit(".", 1)[-1] in _HEAD_NAMES)
    ]
    if not names:
        raise ValueError(
            f"prepare_for_adaptation(method='head'): {type(model).__name__} has no module named "
            f"{' or '.join(_HEAD_NAMES)} and no timm classifier; pass extra_trainable=[...] with method='module'."
        )
    return names


def _selected_modules(model: nn.Module, method: str, groups: list[str] | None) -> list[str]:
    if method == "full":
        return [name for name, _ in model.named_children()]
    if method == "encoder":
        if not isinstance(getattr(model, "encoder", None), nn.Module):
            raise ValueError(
                f"method='encoder' needs a model with an `encoder` submodule; {type(model).__name__} has none."
            )
        return ["encoder"]
    if method == "norm":
        names = [name for name, module in model.named_modules() if isinstance(module, _NORM_TYPES)]
        if not names:
            raise ValueError(
                f"method='norm': {type(model).__name__} has no BatchNorm/LayerNorm/GroupNorm layer (Y-Net has none)."
            )
        return names
    if method == "head":
        return _head_modules(model)
    if method == "module":
        if not groups:
            raise ValueError("method='module' needs groups=[...], e.g. ['scene', 'fusion'] for Y-Net-Mod.")
        return resolve_group_modules(model, groups)
    return []  # bias


def prepare_for_adaptation(
    model: nn.Module,
    method: str,
    *,
    groups: list[str] | None = None,
    extra_trainable: list[str] | None = None,
    adapter_name: str = "default",
    verbose: bool = True,
    **config_kwargs: Any,
) -> tuple[nn.Module, AdaptationSummary]:
    """Prepare ``model`` for one of the paper's adaptation methods; returns ``(model, summary)``.

    Args:
        model: a ``YNet``/``YNetMod``, a timm ViT, or any ``nn.Module``.
        method: ``"mosa"`` and ``"parallel"`` (PA) wrap the model in a ``PeftModel`` (``config_kwargs`` go to
            [`MoSAConfig`] / [`ParallelConfig`]); the others freeze parameters in place: ``"full"`` (FT, everything
            trainable), ``"encoder"`` (ET, the ``encoder`` submodule), ``"norm"`` (BatchNorm/LayerNorm/GroupNorm),
            ``"bias"`` (every bias), ``"head"`` (the timm classifier, else modules named ``head``/``predictor``) and
            ``"module"`` (whole module groups, e.g. ``groups=["scene", "fusion"]`` on Y-Net-Mod or ``["blocks.11"]``
            on a ViT).
        groups: module groups for ``"mosa"``, ``"parallel"`` and ``"module"``.
        extra_trainable: names of further modules to train in full (e.g. ``["head"]`` with ``"norm"``, the paper's
            L5 setting); for the PEFT methods they become ``modules_to_save``.
        adapter_name: adapter name for the PEFT methods.
        verbose: print the summary line.
    """
    if method not in METHODS:
        raise ValueError(f"Unknown adaptation method {method!r}; valid: {', '.join(METHODS)}.")
    if config_kwargs and method not in ("mosa", "parallel"):
        raise TypeError(f"method={method!r} takes no config arguments, got {sorted(config_kwargs)}.")
    extra_trainable = list(extra_trainable or [])
    if method in ("mosa", "parallel"):
        config_cls = MoSAConfig if method == "mosa" else ParallelConfig
        if extra_trainable:
            config_kwargs["modules_to_save"] = list(config_kwargs.get("modules_to_save") or []) + extra_trainable
        model = get_peft_model(model, config_cls(groups=groups, **config_kwargs), adapter_name=adapter_name)
        modules = list(model.base_model.targeted_module_names)
    else:
        modules = _selected_modules(model, method, groups)
        known = {name for name, _ in model.named_modules()}
        missing = [name for name in extra_trainable if name not in known]
        if missing:
            raise ValueError(f"extra_trainable names modules this model does not have: {missing}.")
        modules += extra_trainable
        biases = tuple(n for n, _ in model.named_parameters() if n == "bias" or n.endswith(".bias"))
        _freeze_all_but(model, modules, biases if method == "bias" else ())
        if method == "full":
            for param in model.parameters():
                param.requires_grad_(True)
        if method == "bias":
            modules = sorted({n.rpartition(".")[0] for n in biases}) + extra_trainable
    summary = AdaptationSummary(
        method=method,
        trainable=sum(p.numel() for p in model.parameters() if p.requires_grad),
        total=sum(p.numel() for p in model.parameters()),
        modules=modules,
    )
    if verbose:
        print(summary)
    return model, summary


_OFFICIAL_ADAPTER_KEYS = {".lora_A": ("mosa", ".mosa_A"), ".lora_B": ("mosa", ".mosa_B"),
                          ".parallel_layer.weight": ("parallel", ".parallel_layer.weight")}  # fmt: skip


def _read_state_dict(adapter: str | os.PathLike | dict) -> dict[str, torch.Tensor]:
    if isinstance(adapter, dict):
        return dict(adapter)
    path = os.fspath(adapter)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"load_official: adapter file {path!r} does not exist.")
    if path.endswith(".safetensors"):
        from safetensors.torch import load_file

        return load_file(path)
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict):
        raise TypeError(f"load_official: {path!r} holds a {type(state).__name__}, expected a state dict.")
    return state


def _convert_official_adapter(state: dict[str, torch.Tensor], source: str) -> tuple[str, dict[str, torch.Tensor]]:
    """Return ``(method, {module name + PEFT key suffix: tensor})`` from the authors' adapter keys."""
    converted, methods, unknown = {}, set(), []
    for key, tensor in state.items():
        key = key.removeprefix("module.")
        for official, (method, ours) in _OFFICIAL_ADAPTER_KEYS.items():
            if key.endswith(official):
                converted[key.removesuffix(official) + ours] = tensor
                methods.add(method)
                break
        else:
            unknown.append(key)
    if unknown or len(methods) != 1:
        problem = f"keys that are no MoSA/PA adapter weights: {sorted(unknown)[:6]}" if unknown else (
            "a mix of MoSA and PA keys" if methods else "no adapter keys"
        )  # fmt: skip
        raise ValueError(
            f"load_official: {source} has {problem}; expected the authors' adapter file (keys ending in .lora_A / "
            ".lora_B for MoSA, or .parallel_layer.weight for PA)."
        )
    return methods.pop(), converted


def load_official(
    base: str | os.PathLike | dict | nn.Module,
    adapter: str | os.PathLike | dict | None = None,
    config=None,
    *,
    adapter_name: str = "default",
    preset: str | None = None,
):
    """Build the authors' model, optionally with their adapter, as a ``YNet``/``YNetMod`` or a ``PeftModel``.

    Args:
        base: the authors' pretrained checkpoint (path or state dict; Y-Net or Y-Net-Mod is read from the keys), or
            an already built ``YNet``/``YNetMod``.
        adapter: the authors' adapter state dict (``save_params`` of the trainable parameters): MoSA keys
            ``encoder.stages.S.J.lora_A``/``lora_B`` (loralib conv layout, rank from the shapes, scaling 1/r) or PA
            keys ``encoder.stages.S.J.parallel_layer.weight``. `None` returns the plain model.
        config: a ``YNetConfig``/``YNetModConfig`` for the base (default: read from the checkpoint shapes).
        adapter_name: the name of the adapter in the returned ``PeftModel``.
        preset: dataset preset for the base config (``"sdd_shortterm"``, ...), see ``YNet.from_official_checkpoint``.
    """
    from .models.ynet import YNetPreTrainedModel

    model = base if isinstance(base, nn.Module) else YNetPreTrainedModel.from_official_checkpoint(
        base, config=config, preset=preset
    )  # fmt: skip
    if adapter is None:
        return model
    source = repr(os.fspath(adapter)) if not isinstance(adapter, dict) else "the adapter state dict"
    method, weights = _convert_official_adapter(_read_state_dict(adapter), source)
    modules = dict(model.named_modules())
    suffix = ".mosa_A" if method == "mosa" else ".parallel_layer.weight"
    targets = sorted(key.removesuffix(suffix) for key in weights if key.endswith(suffix))
    for target in targets:
        if not isinstance(modules.get(target), nn.Conv2d):
            raise TypeError(f"load_official: {source} adapts {target!r}, which is no Conv2d of this base model.")
    if method == "mosa":
        first = modules[targets[0]]
        r = weights[f"{targets[0]}.mosa_A"].shape[0] // first.kernel_size[0]
        peft_config = MoSAConfig(r=max(r, 1), target_modules=targets, conv_layout="kernel")
    else:
        peft_config = ParallelConfig(target_modules=targets)
    # check every shape against this base before anything is wrapped, so a mismatch leaves `model` untouched
    layer_cls = MoSAConv2d if method == "mosa" else ParallelConv2d
    for target in targets:
        for suffix_key, shape in layer_cls.expected_shapes(modules[target], peft_config, target).items():
            got = weights.get(f"{target}.{suffix_key}")
            if got is None or tuple(got.shape) != tuple(shape):
                found = "missing" if got is None else f"shape {tuple(got.shape)}"
                raise ValueError(
                    f"load_official: {source}: {target}.{suffix_key} is {found}, but this base model needs "
                    f"{tuple(shape)} (rank {peft_config.r if method == 'mosa' else 'full'}): wrong base for the adapter?"
                )
    peft_model = get_peft_model(model, peft_config, adapter_name=adapter_name)
    result = set_peft_model_state_dict(
        peft_model, {PEFT_MODEL_PREFIX + k: v for k, v in weights.items()}, adapter_name=adapter_name
    )
    if result.unexpected_keys:
        raise RuntimeError(f"load_official: adapter keys were not used: {result.unexpected_keys[:6]}")
    return peft_model.eval()


__all__ = ["METHODS", "AdaptationSummary", "load_official", "prepare_for_adaptation"]
