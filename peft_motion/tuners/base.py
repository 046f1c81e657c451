"""What MoSA and the parallel-adapter (PA) baseline share as PEFT methods.

Both add a delta to the weight of a frozen layer, ``y = base(x) + delta(x)``, choose their targets from the
module-group presets (:mod:`peft_motion.tuners.mosa.presets`), and are registered with PEFT from outside the
library. This module owns:

- :func:`register_peft_method`: adds the method's member to PEFT's closed ``PeftType`` enum (idempotently, Python
  3.10-3.13) and registers the config and tuner classes.
- :class:`GroupTargetingConfig`: the targeting fields (``groups``, ``target_modules``, ...) and a ``from_pretrained``
  that refuses configs of another PEFT type and remembers the folder so the weights can be checked before injection.
- :class:`AdditiveTunerLayer`: forward (disabled / mixed batch / merged / adapted), merge, unmerge.
- :class:`AdditiveTuner`: group resolution, layer dispatch, pre-injection checks of a saved adapter, and the
  ``adapter_names=`` forward hooks for mixed-adapter batches.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from typing import ClassVar

import torch
from peft import PeftConfig
from peft.mapping import PEFT_TYPE_TO_CONFIG_MAPPING, PEFT_TYPE_TO_PREFIX_MAPPING, PEFT_TYPE_TO_TUNER_MAPPING
from peft.tuners.tuners_utils import BaseTuner, BaseTunerLayer, check_adapters_to_merge
from peft.utils import SAFETENSORS_WEIGHTS_NAME, PeftType
from peft.utils import register_peft_method as _peft_register_peft_method
from peft.utils.other import AuxiliaryTrainingWrapper
from torch import nn

from peft_motion.output import warn

from .mosa.presets import resolve_groups


PEFT_MODEL_PREFIX = "base_model.model."


def extend_peft_type(name: str) -> PeftType:
    """Return ``PeftType[name.upper()]``, adding the member to PEFT's closed enum first if it is missing."""
    upper = name.upper()
    if upper in PeftType.__members__:
        return PeftType[upper]
    member = str.__new__(PeftType, upper)
    member._name_ = upper
    member._value_ = upper
    member.__objclass__ = PeftType
    if hasattr(next(iter(PeftType)), "_sort_order_"):  # Python >= 3.11
        member._sort_order_ = len(PeftType._member_names_)
    # Class attribute first: EnumType.__setattr__ refuses names already in _member_map_, and Python >= 3.12 no
    # longer falls back to _member_map_ for attribute access.
    type.__setattr__(PeftType, upper, member)
    PeftType._member_map_[upper] = member
    PeftType._value2member_map_[upper] = member
    PeftType._member_names_.append(upper)
    return member


def register_peft_method(*, name: str, config_cls: type, model_cls: type, prefix: str) -> PeftType:
    """Register a PEFT method defined outside PEFT; calling it again (re-import, reload) is a no-op."""
    peft_type = extend_peft_type(name)
    if (
        PEFT_TYPE_TO_TUNER_MAPPING.get(peft_type) is model_cls
        and PEFT_TYPE_TO_CONFIG_MAPPING.get(peft_type) is config_cls
    ):
        return peft_type
    if peft_type in PEFT_TYPE_TO_TUNER_MAPPING:  # a reloaded module: replace the stale classes
        for mapping in (PEFT_TYPE_TO_CONFIG_MAPPING, PEFT_TYPE_TO_TUNER_MAPPING, PEFT_TYPE_TO_PREFIX_MAPPING):
            mapping.pop(peft_type, None)
    _peft_register_peft_method(name=name, config_cls=config_cls, model_cls=model_cls, prefix=prefix)
    return peft_type


@dataclass
class GroupTargetingConfig(PeftConfig):
    """Targeting fields shared by MoSA and PA; see [`MoSAConfig`] for their documentation."""

    groups: list[str] | None = field(
        default=None,
        metadata={
            "help": (
                "Module-group presets to adapt, resolved from the model type: Y-Net 'stage0'..'stage4', 'encoder'; "
                "Y-Net-Mod 'scene', 'agent', 'fusion', 'encoder'; timm ViT 'attention_qv', 'mlp', 'blocks.N'. "
                "Added to `target_modules`. With neither set, the model type's default group is used."
            )
        },
    )
    target_modules: list[str] | str | None = field(
        default=None,
        metadata={
            "help": (
                "Module names to adapt: a list (exact name or name suffix) or a regex matched against the full name."
            )
        },
    )
    exclude_modules: list[str] | str | None = field(
        default=None, metadata={"help": "Module names (list or regex) never to adapt, even if targeted."}
    )
    modules_to_save: list[str] | None = field(
        default=None,
        metadata={"help": "Modules (besides the adapters) made trainable and saved with the adapter, e.g. a head."},
    )
    target_parameters: list[str] | None = field(
        default=None, metadata={"help": "Unused; PEFT's generic target matching reads it."}
    )

    #: the ``PeftType`` member of the method, set by the subclass
    method_type: ClassVar[str] = ""

    def __post_init__(self):
        super().__post_init__()
        self.peft_type = PeftType[self.method_type]
        if isinstance(self.groups, str):
            self.groups = [self.groups]
        if self.groups is not None and "auto" in self.groups:
            raise ValueError(
                "groups='auto' needs the target windows, which a PEFT config cannot hold: run "
                "`selection = peft_motion.select_groups(model, train_windows, collator, ...)` and pass "
                "`groups=selection.groups` (or use `selection.config()`)."
            )
        if self.groups is not None:
            if not self.groups or not all(isinstance(g, str) for g in self.groups):
                raise ValueError(f"`groups` must be a non-empty list of group names, got {self.groups!r}.")
            self.groups = list(dict.fromkeys(self.groups))
            if isinstance(self.target_modules, str):
                raise ValueError(
                    "`groups` cannot be combined with a regex `target_modules`; pass `target_modules` as a list of "
                    "module names, or fold the groups' modules into the regex."
                )
        if isinstance(self.target_modules, (list, tuple)):
            self.target_modules = set(self.target_modules)
        if isinstance(self.exclude_modules, (list, tuple)):
            self.exclude_modules = set(self.exclude_modules)

        if self.task_type is not None:
            raise ValueError(
                f"`task_type` must be None for motion forecasters (got {self.task_type!r}): PEFT's task wrappers "
                "expect text-model inputs such as `input_ids`."
            )

    def to_dict(self) -> dict:
        """The config as saved (``adapter_config.json``): a base loaded from the model zoo's folder is recorded by
        its entry name, so that a pushed adapter stays loadable (``peft_motion.zoo.load(name)``). In memory the
        local path stays, so that saving finds the base's ``config.json`` without asking the Hub."""
        from peft_motion.tuners.cards import portable_base_name

        data = super().to_dict()
        entry = portable_base_name(data.get("base_model_name_or_path"))
        if entry and "/" not in entry:
            data["base_model_name_or_path"] = entry
        return data

    @classmethod
    def from_pretrained(cls, pretrained_model_name_or_path: str, subfolder: str | None = None, **kwargs):
        """Load the config, refusing one of another PEFT type, and remember its folder for the weight checks."""
        config = super().from_pretrained(pretrained_model_name_or_path, subfolder=subfolder, **kwargs)
        if not isinstance(config, cls):
            raise TypeError(
                f"The adapter config at {pretrained_model_name_or_path!r} is of PEFT type "
                f"{getattr(config.peft_type, 'value', config.peft_type)!r}, not {cls.method_type!r}; load it with "
                f"`{type(config).__name__}.from_pretrained` or `PeftModel.from_pretrained`."
            )
        folder = os.path.join(pretrained_model_name_or_path, subfolder) if subfolder else pretrained_model_name_or_path
        if os.path.isfile(os.path.join(folder, SAFETENSORS_WEIGHTS_NAME)):
            config._adapter_weights_file = os.path.join(folder, SAFETENSORS_WEIGHTS_NAME)
        return config


class AdditiveTunerLayer(BaseTunerLayer):
    """Mixin for layers whose adapters add a weight delta: ``y = base(x) + sum_a delta_a(x)``.

    Subclasses define ``adapter_layer_names`` (the first one is the per-adapter container used to list adapters),
    ``get_delta_weight(adapter)`` (the delta in the base weight's shape, scaling included) and
    ``adapter_forward(x, adapter)`` (the delta's contribution to the output for input ``x``). Where the delta may
    be folded into the base weight for the forward (``foldable``), ``forward_with_weight`` runs the base layer's
    operation with another weight: one op instead of two.
    """

    def __init__(self, base_layer: nn.Module) -> None:
        self.base_layer = base_layer
        self._disable_adapters = False
        self.merged_adapters = []
        # PEFT's layer attributes (LoRA keeps them): features of a Linear, channels of a Conv2d
        base = base_layer.get_base_layer() if isinstance(base_layer, BaseTunerLayer) else base_layer
        if isinstance(base, nn.Conv2d):
            self.in_features, self.out_features = base.in_channels, base.out_channels
        elif isinstance(base, nn.Linear):
            self.in_features, self.out_features = base.in_features, base.out_features

    def supports_lora_conversion(self, adapter_name: str = "default") -> bool:
        """Additive: ``W' = W + get_delta_weight(adapter)``, so PEFT's ``convert_to_lora`` can take it."""
        return True

    def _get_additive_delta(self, adapter_name: str = "default") -> torch.Tensor:
        return self.get_delta_weight(adapter_name)

    @property
    def _adapter_container(self):
        return getattr(self, self.adapter_layer_names[0])

    def get_delta_weight(self, adapter: str) -> torch.Tensor:
        raise NotImplementedError

    def adapter_forward(self, x: torch.Tensor, adapter: str) -> torch.Tensor:
        raise NotImplementedError

    @classmethod
    def expected_shapes(cls, base_layer: nn.Module, config: PeftConfig, module_name: str) -> dict[str, tuple]:
        """Shapes of the saved adapter tensors (key suffix -> shape) this layer would create for ``config``."""
        raise NotImplementedError

    def _finish_update(self, adapter_name: str, inference_mode: bool) -> None:
        self._move_adapter_to_device_of_base_layer(adapter_name)
        self.set_adapter(self.active_adapters, inference_mode=inference_mode)

    def merge(self, safe_merge: bool = False, adapter_names: list[str] | None = None) -> None:
        """Add the deltas of ``adapter_names`` (default: the active adapters) to the base weight."""
        adapter_names = check_adapters_to_merge(self, adapter_names)
        base_layer = self.get_base_layer()
        for adapter in adapter_names:
            if adapter not in self._adapter_container:
                continue
            delta = self.get_delta_weight(adapter).to(base_layer.weight.dtype)
            if safe_merge:
                merged = base_layer.weight.data + delta
                if not torch.isfinite(merged).all():
                    raise ValueError(f"NaNs detected in the merged weights. The adapter {adapter} seems to be broken.")
                base_layer.weight.data = merged
            else:
                base_layer.weight.data += delta
            self.merged_adapters.append(adapter)

    def unmerge(self) -> None:
        """Subtract every merged delta from the base weight again."""
        if not self.merged:
            warn("Already unmerged. Nothing to do.")
            return
        base_layer = self.get_base_layer()
        while self.merged_adapters:
            adapter = self.merged_adapters.pop()
            base_layer.weight.data -= self.get_delta_weight(adapter).to(base_layer.weight.dtype)

    def foldable(self, adapter: str) -> bool:
        """Whether the adapter's delta may be added to the base weight for the forward (one op instead of two)."""
        return False

    def forward_with_weight(self, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        """The base layer's forward with ``weight`` in place of its own (needed when ``foldable`` can be True)."""
        raise NotImplementedError

    def _folded_weight(self, adapters: list[str]) -> torch.Tensor:
        weight = self.base_layer.weight
        for adapter in adapters:
            weight = weight + self.get_delta_weight(adapter).to(weight.dtype)
        return weight

    def _forward_adapters(self) -> list[str]:
        return [a for a in self.active_adapters if a in self._adapter_container]

    def single_conv(self) -> tuple[nn.Conv2d, torch.Tensor] | None:
        """``(conv, weight)`` with this layer's forward equal to ``conv._conv_forward(x, weight, conv.bias)`` when it
        is one plain convolution (adapters disabled, merged, or all foldable), else None: lets a caller fuse that
        convolution with the op after it (:func:`peft_motion.models.ynet.fused.run_layers`)."""
        base = self.base_layer
        if type(base) is not nn.Conv2d or (self.disable_adapters and self.merged):  # that forward unmerges first
            return None
        adapters = self._forward_adapters()
        if self.disable_adapters or self.merged or not adapters:
            return base, base.weight
        if not all(self.foldable(adapter) for adapter in adapters):
            return None
        return base, self._folded_weight(adapters)

    def _adapted_forward(self, x: torch.Tensor, adapters: list[str]) -> torch.Tensor:
        # Folding needs a plain base layer: a wrapped one (another PEFT method) must run its own forward.
        plain_base = self.base_layer is self.get_base_layer()
        folded = [a for a in adapters if plain_base and self.foldable(a)]
        if folded:
            result = self.forward_with_weight(x, self._folded_weight(folded))
        else:
            result = self.base_layer(x)
        for adapter in adapters:
            if adapter not in folded:
                result = result + self.adapter_forward(x, adapter).to(result.dtype)
        return result

    def _mixed_batch_forward(self, x: torch.Tensor, adapter_names: list[str]) -> torch.Tensor:
        if x.shape[0] == 1 and len(adapter_names) > 1:
            # an input shared by the whole batch (Y-Net's scene map) becomes per-sample once adapters differ
            x = x.expand(len(adapter_names), *x.shape[1:])
        if len(adapter_names) != x.shape[0]:
            raise ValueError(
                "Length of `adapter_names` should be the same as the number of inputs, but got "
                f"{len(adapter_names)} and {x.shape[0]} respectively (give one adapter name, or '__base__', per sample)."
            )
        result = self.base_layer(x)
        for adapter in sorted(set(adapter_names) & set(self._adapter_container)):
            rows = torch.tensor([i for i, name in enumerate(adapter_names) if name == adapter], device=x.device)
            delta = self.adapter_forward(x.index_select(0, rows), adapter).to(result.dtype)
            result = result.index_add(0, rows, delta)
        return result

    def forward(self, x: torch.Tensor, adapter_names: list[str] | None = None) -> torch.Tensor:
        if self.disable_adapters:
            if self.merged:
                self.unmerge()
            return self.base_layer(x)
        if adapter_names is not None:
            if self.merged:
                raise ValueError(
                    "Cannot pass `adapter_names` when there are merged adapters, please call `unmerge_adapter` first."
                )
            return self._mixed_batch_forward(x, adapter_names)
        adapters = self._forward_adapters()
        if self.merged or not adapters:
            return self.base_layer(x)
        return self._adapted_forward(x, adapters)


def _adapters_of(layer: BaseTunerLayer) -> set[str]:
    return set(getattr(layer, layer.adapter_layer_names[0], {}) or {})


class UnsupportedTargetError(TypeError, ValueError):
    """A target layer of a type the method cannot adapt (PEFT raises ``ValueError`` here, earlier versions of this
    package ``TypeError``: both catch it)."""


def _batch_size(args, kwargs) -> int | None:
    """The batch of a model call: the largest leading size of its tensor inputs (a scene map of batch 1 may be shared
    by the batch), or None without tensors."""
    sizes = [value.shape[0] for value in (*args, *kwargs.values()) if isinstance(value, torch.Tensor) and value.ndim]
    return max(sizes) if sizes else None


def _adapter_names_pre_forward_hook(module, args, kwargs, adapter_names):
    return args, {**kwargs, "adapter_names": adapter_names}


class AdditiveTuner(BaseTuner):
    """BaseTuner for :class:`AdditiveTunerLayer` methods: presets, dispatch, load checks, mixed batches.

    Subclasses set ``prefix``, ``tuner_layer_cls`` and ``layers_mapping`` (torch layer type -> adapter layer class).
    """

    target_module_mapping: ClassVar[dict[str, list[str]]] = {}
    layers_mapping: ClassVar[dict[type[nn.Module], type[AdditiveTunerLayer]]]

    def inject_adapter(self, model: nn.Module, adapter_name: str, *args, **kwargs):
        """PEFT's injection, made atomic: when a target fails half-way (a ReLU among the targets, say), the layers
        replaced so far are unwrapped again and the model is left as it was."""
        from .loading import tuner_layer_names, unwrap_tuner_layers

        before = tuner_layer_names(model)
        had = {name for name in before if adapter_name in _adapters_of(model.get_submodule(name))}
        try:
            return super().inject_adapter(model, adapter_name, *args, **kwargs)
        except BaseException:
            for name in before - had:
                module = model.get_submodule(name)
                if adapter_name in _adapters_of(module):
                    module.delete_adapter(adapter_name)
            unwrap_tuner_layers(model, keep=before)
            raise

    def _check_new_adapter_config(self, config: PeftConfig) -> None:
        super()._check_new_adapter_config(config)
        biased = [name for name, cfg in self.peft_config.items() if getattr(cfg, "bias", "none") != "none"]
        if len(self.peft_config) > 1 and biased:
            raise ValueError(
                f"{type(self).__name__} supports only 1 adapter with bias != 'none' when several adapters are "
                f"loaded (adapters with bias: {biased}); set bias='none' on all but one."
            )
        weights_file = config.__dict__.pop("_adapter_weights_file", None)
        if weights_file is not None:
            self._check_saved_adapter(config, weights_file)

    def _check_saved_adapter(self, config: PeftConfig, weights_file: str) -> None:
        """Check a saved adapter against this model before anything is injected, so a bad file changes nothing."""
        from safetensors.torch import load_file

        try:
            tensors = load_file(weights_file)
        except Exception as exc:  # safetensors raises its own error types for truncated or corrupted files
            raise ValueError(
                f"Could not read the adapter weights {weights_file!r} (corrupted or truncated safetensors file?): "
                f"{exc}"
            ) from exc
        modules = dict(self.model.named_modules())
        for key, tensor in tensors.items():
            module_key, sep, param = key.removeprefix(PEFT_MODEL_PREFIX).partition(f".{self.prefix}")
            if not sep:
                continue  # biases and modules_to_save, checked by load_state_dict
            module = modules.get(module_key)
            if module is None:
                raise ValueError(
                    f"{weights_file!r} adapts {module_key!r}, which this model does not have: the adapter was saved "
                    "for another base model."
                )
            if isinstance(module, BaseTunerLayer):
                module = module.get_base_layer()
            expected = self._layer_class_for(config, module, module_key).expected_shapes(module, config, module_key)
            want = expected.get(self.prefix + param)
            if want is not None and tuple(tensor.shape) != tuple(want):
                raise ValueError(
                    f"{weights_file!r}: {key} has shape {tuple(tensor.shape)}, but module {module_key!r} of this model "
                    f"({module}) needs {tuple(want)}: the adapter was saved for another base model."
                )

    def _prepare_adapter_config(self, peft_config: PeftConfig, model_config: dict) -> PeftConfig:
        from peft_motion import zoo

        # an adapter saved with a zoo entry's name (GroupTargetingConfig.to_dict) points at the base's folder in
        # memory, as an absolute path, so that saving it again (from any folder) finds the base's config.json
        # without asking the Hub
        name = peft_config.base_model_name_or_path
        if name and "/" not in name and name in zoo.list():
            folder = os.path.abspath(name) if os.path.isdir(name) else str(zoo.path(name))
            peft_config.base_model_name_or_path = folder
        # groups (or, with no target given at all, the model type's default groups) become module names
        if peft_config.groups is not None or peft_config.target_modules is None:
            names, groups = resolve_groups(self.model, model_config, peft_config.groups, tuple(self.layers_mapping))
            peft_config.groups = groups
            peft_config.target_modules = set(peft_config.target_modules or ()) | set(names)
        return peft_config

    def _layer_class_for(self, config: PeftConfig, target: nn.Module, key: str) -> type[AdditiveTunerLayer]:
        for layer_type, layer_cls in self.layers_mapping.items():
            if isinstance(target, layer_type):
                return layer_cls
        supported = ", ".join(f"`torch.nn.{t.__name__}`" for t in self.layers_mapping)
        raise UnsupportedTargetError(
            f"Target module {target} is not supported. Currently, only the following modules are supported: "
            f"{supported}. ({self.prefix.rstrip('_').upper()} cannot adapt {key!r}: narrow `target_modules`/`groups` "
            "or add it to `exclude_modules`.)"
        )

    def _create_and_replace(self, peft_config, adapter_name, target, target_name, parent, current_key, **kwargs):
        if isinstance(target, self.tuner_layer_cls):
            target.update_layer(adapter_name, peft_config, inference_mode=peft_config.inference_mode)
            return
        base = target.get_base_layer() if isinstance(target, BaseTunerLayer) else target
        layer_cls = self._layer_class_for(peft_config, base, current_key)
        new_module = layer_cls(target, adapter_name, peft_config, module_name=current_key)
        if adapter_name not in self.active_adapters:
            new_module.requires_grad_(False)
        self._replace_module(parent, target_name, new_module, target)

    @contextmanager
    def _enable_peft_forward_hooks(self, *args, **kwargs):
        # PeftModel.forward enters this with its kwargs; only `adapter_names` concerns us
        adapter_names = kwargs.pop("adapter_names", None)
        if adapter_names is None:
            yield
            return
        batch = _batch_size(args, kwargs)
        if batch is not None and isinstance(adapter_names, (list, tuple)) and len(adapter_names) != batch:
            raise ValueError(
                "Length of `adapter_names` should be the same as the number of inputs, but got "
                f"{len(adapter_names)} and {batch} respectively (one adapter name, or '__base__', per sample)."
            )
        with self.mixed_adapter_batch(adapter_names):
            yield

    @contextmanager
    def mixed_adapter_batch(self, adapter_names: list[str]):
        """Inside this context each sample ``i`` of a forward uses adapter ``adapter_names[i]`` ('__base__': none).

        ``peft_model(..., adapter_names=names)`` does this for one forward; the context also covers other methods
        that run the model, e.g. ``with peft_model.mixed_adapter_batch(names): peft_model.predict(...)``.
        """
        if self.training:
            raise ValueError("Cannot pass `adapter_names` when the model is in training mode; call `model.eval()`.")
        if isinstance(adapter_names, str) or not isinstance(adapter_names, (list, tuple)):
            raise TypeError(f"`adapter_names` must be a list of str, one per sample, got {type(adapter_names)}.")
        known = set()
        for module in self.modules():
            if isinstance(module, self.tuner_layer_cls):
                known |= set(module._adapter_container)
        unknown = {name for name in adapter_names if name != "__base__"} - known
        if unknown:
            raise ValueError(
                f"Trying to infer with non-existing adapter(s): {', '.join(sorted(unknown))}; known: {sorted(known)}."
            )
        hook = partial(_adapter_names_pre_forward_hook, adapter_names=list(adapter_names))
        handles = [
            module.register_forward_pre_hook(hook, with_kwargs=True)
            for module in self.modules()
            if isinstance(module, (self.tuner_layer_cls, AuxiliaryTrainingWrapper))
        ]
        try:
            yield
        finally:
            for handle in handles:
                handle.remove()
