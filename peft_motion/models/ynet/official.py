"""Loading checkpoints saved by the authors' code (Y-Net ``*_weights.pt``, MoSA ``ckpts/*.pt``), safe by default.

The authors save ``model.state_dict()`` of their ``YNetTorch`` (plus the pickled segmentation network in the
original Y-Net files). A plain state dict loads with ``torch.load(weights_only=True)``; a whole pickled module
needs the caller's explicit ``allow_pickle=True``. The segmentation keys are dropped, the architecture
(Y-Net or Y-Net-Mod, obs_len, pred_len, number of waypoints, channels) is read from the tensor shapes, and every
key or shape that does not match is reported.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from peft_motion.output import warn

from ...errors import DataFileNotFoundError, UnsafeFileError
from .configuration_ynet import YNET_PRESETS, YNetConfig, YNetModConfig


_WRAPPER_KEYS = ("state_dict", "model_state_dict", "model")
_KEY_PREFIXES = ("module.", "model.")
_SEGMENTATION_MARK = "segmentation"
_MAX_LISTED = 8


def _listing(keys) -> str:
    keys = sorted(keys)
    shown = ", ".join(keys[:_MAX_LISTED])
    return shown + (f", ... ({len(keys) - _MAX_LISTED} more)" if len(keys) > _MAX_LISTED else "")


def clean_official_state_dict(state_dict: Mapping[str, Any]) -> dict[str, Tensor]:
    """Unwrap ``{"state_dict"|"model_state_dict"|"model": ...}``, strip ``module.``/``model.`` prefixes and drop the
    segmentation network's keys (any key containing ``segmentation``, as the authors' ``save_params`` does)."""
    for wrapper in _WRAPPER_KEYS:
        if wrapper in state_dict and isinstance(state_dict[wrapper], Mapping):
            state_dict = state_dict[wrapper]
            break
    cleaned = {}
    for key, value in state_dict.items():
        if not isinstance(value, Tensor):
            continue
        for prefix in _KEY_PREFIXES:
            key = key.removeprefix(prefix)
        if _SEGMENTATION_MARK not in key:
            cleaned[key] = value
    return cleaned


def read_official_checkpoint(path_or_state_dict, allow_pickle: bool = False) -> dict[str, Tensor]:
    """The cleaned state dict of a checkpoint file, a state dict, or an ``nn.Module``."""
    source = path_or_state_dict
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if not path.is_file():
            raise DataFileNotFoundError(f"official checkpoint {str(path)!r} does not exist")
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            source = load_file(path)
        else:
            try:
                source = torch.load(path, map_location="cpu", weights_only=True)
            except pickle.UnpicklingError as error:
                if not allow_pickle:
                    raise UnsafeFileError(
                        f"{str(path)!r} is not a plain state dict (it pickles Python objects, probably a whole "
                        "module). Load it only if you trust its source, with allow_pickle=True, and save "
                        "model.save_pretrained() once to get a safe copy."
                    ) from error
                warn(
                    f"Unpickling {str(path)!r} with weights_only=False: this runs code stored in the file. "
                    "Do this only for files from a trusted source."
                )
                source = torch.load(path, map_location="cpu", weights_only=False)
    if isinstance(source, nn.Module):
        source = source.state_dict()
    if not isinstance(source, Mapping):
        raise TypeError(
            f"official checkpoint must be a path, a state dict or an nn.Module, got {type(source).__name__}"
        )
    return clean_official_state_dict(source)


def _shape(state_dict: Mapping[str, Tensor], key: str) -> torch.Size:
    if key not in state_dict:
        raise ValueError(f"official checkpoint has no {key!r}; this is not a Y-Net / Y-Net-Mod checkpoint")
    return state_dict[key].shape


def is_modular_checkpoint(state_dict: Mapping[str, Tensor]) -> bool:
    return any(key.startswith("encoder.scene_stages.") for key in state_dict)


def infer_config_kwargs(state_dict: Mapping[str, Tensor], semantic_classes: int = 6) -> dict[str, Any]:
    """Architecture fields read from the tensor shapes (plus ``n_fusion`` for Y-Net-Mod checkpoints)."""
    decoder_channels = [_shape(state_dict, f"goal_decoder.decoder.{i}.0.weight")[0] for i in range(5)]
    pred_len = _shape(state_dict, "goal_decoder.predictor.weight")[0]
    num_waypoints = (
        _shape(state_dict, "traj_decoder.center.0.weight")[1] - _shape(state_dict, "goal_decoder.center.0.weight")[1]
    )
    if is_modular_checkpoint(state_dict):
        semantic_classes = _shape(state_dict, "encoder.scene_stages.0.0.weight")[1]
        obs_len = _shape(state_dict, "encoder.motion_stages.0.0.weight")[1]
        n_separate = len({key.split(".")[2] for key in state_dict if key.startswith("encoder.scene_stages.")})
        half = [_shape(state_dict, "encoder.scene_stages.0.0.weight")[0]] + [
            _shape(state_dict, f"encoder.scene_stages.{i}.1.weight")[0] for i in range(1, n_separate)
        ]
        n_fusion = 5 - n_separate
        fused = [_shape(state_dict, f"encoder.fusion_stages.{i}.1.weight")[0] for i in range(n_fusion)]
        extra = {"n_fusion": n_fusion}
        encoder_channels = [2 * c for c in half] + fused
    else:
        first = _shape(state_dict, "encoder.stages.0.0.weight")
        obs_len = first[1] - semantic_classes
        if obs_len < 1:
            raise ValueError(
                f"official checkpoint: encoder.stages.0.0 takes {first[1]} channels, fewer than "
                f"semantic_classes={semantic_classes} + 1"
            )
        encoder_channels = [first[0]] + [_shape(state_dict, f"encoder.stages.{i}.1.weight")[0] for i in range(1, 5)]
        extra = {}
    return dict(
        semantic_classes=int(semantic_classes),
        obs_len=int(obs_len),
        pred_len=int(pred_len),
        num_waypoints=int(num_waypoints),
        encoder_channels=[int(c) for c in encoder_channels],
        decoder_channels=[int(c) for c in decoder_channels],
        **extra,
    )


def _config_from_shapes(config_cls: type[YNetConfig], shapes: dict[str, Any], preset: str | None) -> YNetConfig:
    num_waypoints = shapes.pop("num_waypoints")
    if preset is None:
        horizon = (shapes["obs_len"], shapes["pred_len"], num_waypoints)
        matching = [
            name
            for name, values in YNET_PRESETS.items()
            if (values["obs_len"], values["pred_len"], len(values["waypoints"])) == horizon
        ]
        if not matching:
            if num_waypoints != 1:
                raise ValueError(
                    f"official checkpoint has {num_waypoints} waypoints for pred_len={shapes['pred_len']}, which no "
                    f"preset matches; pass config= with the waypoint indices"
                )
            return config_cls(waypoints=[shapes["pred_len"] - 1], **shapes)
        preset = matching[0]
        warn(
            f"official checkpoint: dataset fields (resize_factor, temperature, rel_threshold) were taken from preset "
            f"{preset!r}; pass preset= or config= if the checkpoint was trained on another dataset",
        )
    config = config_cls.from_preset(preset, **shapes)
    if config.num_waypoints != num_waypoints:
        raise ValueError(
            f"official checkpoint has {num_waypoints} waypoint channels but preset {preset!r} has {config.waypoints}"
        )
    return config


def load_official_checkpoint(
    model_cls,
    path_or_state_dict,
    config: YNetConfig | None = None,
    allow_pickle: bool = False,
    preset: str | None = None,
    by_kind: Mapping[bool, type] | None = None,
):
    """Build ``model_cls`` (``YNet`` or ``YNetMod``) from an official checkpoint and load it with ``strict=True``;
    with ``by_kind`` (``{False: YNet, True: YNetMod}``) the class is picked by the checkpoint's keys instead. Returns
    the model in eval mode. The model classes come from the caller: this module imports none."""
    state_dict = read_official_checkpoint(path_or_state_dict, allow_pickle=allow_pickle)
    modular = is_modular_checkpoint(state_dict)
    if by_kind is not None:
        model_cls = by_kind[modular]
    if modular != issubclass(model_cls.config_class, YNetModConfig):
        found, right = (
            ("Y-Net-Mod (encoder.scene_stages.*)", "YNetMod") if modular else ("Y-Net (encoder.stages.*)", "YNet")
        )
        raise ValueError(
            f"{model_cls.__name__}.from_official_checkpoint: the checkpoint is a {found}; "
            f"use {right}.from_official_checkpoint"
        )
    config_cls = YNetModConfig if modular else YNetConfig
    if config is None:
        config = _config_from_shapes(config_cls, infer_config_kwargs(state_dict), preset)
    elif not isinstance(config, config_cls):
        raise TypeError(f"{model_cls.__name__}.from_official_checkpoint: config must be a {config_cls.__name__}")
    model = model_cls(config)
    expected = model.state_dict()
    missing = expected.keys() - state_dict.keys()
    unexpected = state_dict.keys() - expected.keys()
    mismatched = [
        f"{key} {tuple(state_dict[key].shape)} vs model {tuple(expected[key].shape)}"
        for key in expected.keys() & state_dict.keys()
        if state_dict[key].shape != expected[key].shape
    ]
    if missing or unexpected or mismatched:
        problems = []
        if missing:
            problems.append(f"missing {len(missing)} keys: {_listing(missing)}")
        if unexpected:
            hint = " (adapter keys: load those through the MoSA tuner)" if any("lora" in k for k in unexpected) else ""
            problems.append(f"unexpected {len(unexpected)} keys{hint}: {_listing(unexpected)}")
        if mismatched:
            problems.append(f"{len(mismatched)} shape mismatches: {_listing(mismatched)}")
        raise ValueError(
            f"{model_cls.__name__}.from_official_checkpoint: checkpoint does not match the architecture of "
            f"{type(config).__name__}(obs_len={config.obs_len}, pred_len={config.pred_len}, "
            f"waypoints={config.waypoints}): " + "; ".join(problems)
        )
    model.load_state_dict(state_dict, strict=True)
    return model.eval()
