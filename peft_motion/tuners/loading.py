"""Atomic adapter loads: a failed load leaves the model exactly as it was, and an adapter loads whole or not at all.

PEFT injects an adapter's layers before it reads the weights, so a missing or refused weights file, or a file
holding none of the adapter's keys, leaves a half-made adapter behind (registered, injected, freshly initialised).
On import, :func:`install_atomic_loading` wraps ``PeftModel.from_pretrained`` and ``PeftModel.load_adapter``:

- before loading, a folder whose weights carry one method's parameter prefix (``mosa_``, ``parallel_``, ``lora_``)
  while its ``adapter_config.json`` names another method is refused (a MoSA folder loads as MoSA or not at all);
- after loading, every parameter of the new adapter must have come from the file (PEFT only warns);
- on any failure the new adapter is deleted, injected layers are unwrapped to their base layers, ``peft_config`` and
  every tensor of the state dict are restored, and the error is raised again.

``get_peft_model`` / ``inject_adapter`` are made atomic by :class:`~peft_motion.tuners.base.AdditiveTuner` itself.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from peft.tuners.tuners_utils import BaseTunerLayer
from torch import nn


__all__ = ["install_atomic_loading", "tuner_layer_names", "unwrap_tuner_layers"]

_PREFIXES = {"MOSA": "mosa_", "PARALLEL": "parallel_", "LORA": "lora_"}


def tuner_layer_names(model: nn.Module) -> set[str]:
    return {name for name, module in model.named_modules() if isinstance(module, BaseTunerLayer)}


def unwrap_tuner_layers(model: nn.Module, keep: set[str] = frozenset()) -> None:
    """Replace every tuner layer of ``model`` not named in ``keep`` by its base layer (outermost first)."""
    for name in sorted(tuner_layer_names(model) - set(keep), key=lambda n: n.count(".")):
        try:
            module = model.get_submodule(name)
        except AttributeError:  # inside a layer unwrapped already
            continue
        parent_name, _, child = name.rpartition(".")
        parent = model.get_submodule(parent_name) if parent_name else model
        setattr(parent, child, module.get_base_layer())


def _saved_method_mismatch(model_id, subfolder: str | None) -> str | None:
    """A message when the folder's weights use another method's parameter prefix than its config names."""
    folder = Path(model_id) / (subfolder or "")
    config_file, weights = folder / "adapter_config.json", folder / "adapter_model.safetensors"
    if not (config_file.is_file() and weights.is_file()):
        return None
    from safetensors import SafetensorError, safe_open

    try:
        peft_type = str(json.loads(config_file.read_text()).get("peft_type"))
        with safe_open(str(weights), framework="pt") as handle:
            keys = list(handle.keys())
    except (OSError, ValueError, SafetensorError):  # unreadable files are the loader's to report
        return None
    found = {method for method, prefix in _PREFIXES.items() if any(f".{prefix}" in key for key in keys)}
    if found and peft_type in _PREFIXES and peft_type not in found:
        return (
            f"{config_file} says peft_type {peft_type!r}, but {weights.name} holds {sorted(found)} parameters "
            f"({_PREFIXES[min(found)]}*): the folder's config and weights disagree; refusing to load it"
        )
    return None


def _check_all_adapter_weights_loaded(model, adapter_name: str, load_result, model_id) -> None:
    config = model.peft_config.get(adapter_name)
    prefix = _PREFIXES.get(str(getattr(config.peft_type, "value", config.peft_type)))
    if prefix is None or load_result is None:
        return
    missing = [k for k in getattr(load_result, "missing_keys", ()) if prefix in k and f".{adapter_name}" in k]
    expected = [n for n, _ in model.named_parameters() if prefix in n and f".{adapter_name}" in n]
    if missing:
        raise ValueError(
            f"{model_id}: the adapter weights lack {len(missing)} of the {len(expected)} parameters of adapter "
            f"{adapter_name!r} (e.g. {missing[0]}): the file was saved for another adapter or model; refusing to run "
            "freshly initialised weights"
        )


def _restore(model: nn.Module, state: dict[str, torch.Tensor], layers: set[str]) -> None:
    unwrap_tuner_layers(model, keep=layers)
    current = model.state_dict()
    with torch.no_grad():
        for key, value in state.items():
            if key in current and current[key].shape == value.shape:
                current[key].copy_(value)


def install_atomic_loading() -> None:
    """Wrap ``PeftModel.from_pretrained`` and ``PeftModel.load_adapter`` (idempotent)."""
    from peft import PeftModel

    if getattr(PeftModel.load_adapter, "_peft_motion", False):
        return
    original_load_adapter = PeftModel.load_adapter
    original_from_pretrained = PeftModel.from_pretrained.__func__

    def load_adapter(self, model_id, adapter_name, *args, **kwargs):
        message = _saved_method_mismatch(model_id, kwargs.get("subfolder"))
        if message:
            raise ValueError(message)
        existed = adapter_name in self.peft_config
        configs = dict(self.peft_config)
        state = {k: v.detach().clone() for k, v in self.state_dict().items()}
        layers = tuner_layer_names(self)
        try:
            result = original_load_adapter(self, model_id, adapter_name, *args, **kwargs)
            _check_all_adapter_weights_loaded(self, adapter_name, result, model_id)
            return result
        except BaseException:
            if not existed:
                for module in self.modules():
                    if isinstance(module, BaseTunerLayer) and adapter_name in getattr(
                        module, "_adapter_container", ()
                    ):
                        module.delete_adapter(adapter_name)
                self.peft_config.clear()
                self.peft_config.update(configs)
            _restore(self, state, layers)
            raise

    def from_pretrained(cls, model, model_id, *args, **kwargs):
        message = _saved_method_mismatch(model_id, kwargs.get("subfolder"))
        if message:
            raise ValueError(message)
        had_config = hasattr(model, "peft_config")
        state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        layers = tuner_layer_names(model)
        try:
            return original_from_pretrained(cls, model, model_id, *args, **kwargs)
        except BaseException:
            _restore(model, state, layers)
            if not had_config and hasattr(model, "peft_config"):
                del model.peft_config
            raise

    load_adapter._peft_motion = True
    load_adapter.__doc__ = original_load_adapter.__doc__
    from_pretrained.__doc__ = original_from_pretrained.__doc__
    PeftModel.load_adapter = load_adapter
    PeftModel.from_pretrained = classmethod(from_pretrained)
