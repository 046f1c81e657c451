"""Tiny seeded Y-Net models and batches shared by the model tests."""

import torch

from peft_motion import YNet, YNetConfig, YNetMod, YNetModConfig


TINY_CHANNELS = {"encoder_channels": [4, 4, 8, 8, 8], "decoder_channels": [8, 8, 8, 4, 4]}
PRESETS = ("sdd_shortterm", "sdd_longterm", "ind_shortterm", "ind_longterm")
MODEL_CLASSES = {"ynet": (YNet, YNetConfig), "ynet_mod": (YNetMod, YNetModConfig)}


def tiny_model(kind="ynet", preset="sdd_shortterm", seed=0, **overrides):
    model_cls, config_cls = MODEL_CLASSES[kind]
    torch.manual_seed(seed)
    return model_cls(config_cls.from_preset(preset, **{**TINY_CHANNELS, **overrides})).eval()


def make_batch(model, batch=2, height=64, width=96, seed=0):
    """A random semantic scene, observed/future positions inside it and the observed distance maps."""
    cfg = model.config
    generator = torch.Generator().manual_seed(seed)
    size = torch.tensor([width - 1.0, height - 1.0])
    scene = torch.rand(batch, cfg.semantic_classes, height, width, generator=generator)
    observed = torch.rand(batch, cfg.obs_len, 2, generator=generator) * size
    future = torch.rand(batch, cfg.pred_len, 2, generator=generator) * size
    return {
        "scene": scene,
        "observed_maps": model.distance_maps(observed, scene),
        "observed": observed,
        "future": future,
    }
