"""Y-Net and Y-Net-Mod in timm's registry: ``timm.create_model("ynet_sdd_shortterm")`` and so on for every preset.

Provenance: the architecture is Y-Net (Mangalam et al., "From Goals, Waypoints & Paths To Long Term Human
Trajectory Forecasting", ICCV 2021; code HarshayuGirase/Human-Path-Prediction @ a345ada) and its modular variant
from MoSA (Kothari et al., "Motion Style Transfer: Modular Low-Rank Adaptation for Deep Motion Forecasting",
CoRL 2022; code vita-epfl/motion-style-transfer @ 9a82828). The presets are the MoSA YAMLs. No weights are
hosted: convert the authors' checkpoints with ``YNet.from_official_checkpoint`` or load them here with
``pretrained=True, pretrained_cfg_overlay=dict(file=path)``, which goes through :func:`checkpoint_filter_fn`.

The models built here are the transformers classes (:class:`YNet`, :class:`YNetMod`), so ``save_pretrained`` and
PEFT work on them unchanged. timm's ``in_chans`` is ``semantic_classes + obs_len`` and ``num_classes`` has no
meaning (both are checked, then dropped); other keyword arguments override config fields, and a keyword that
is no config field is a ``TypeError`` (as for any timm model). ``features_only`` is refused: the encoder's six
feature maps are ``model.encode(scene, observed_maps)``.

``ynet_sdd_trajnet`` (128-px crops), ``ynet_sdd_trajnet_192`` (continued on 192-px crops) and
``ynet_mod_sdd_trajnet_192`` (Y-Net-Mod by the same two-stage recipe) are the models trained by this package on the
SDD TrajNet split (``model_zoo/<name>``); ``pretrained=True`` loads their shipped weights from the zoo folder,
offline.
"""

from __future__ import annotations

from timm.models import build_model_with_cfg, generate_default_cfgs, register_model

from ... import zoo
from .configuration_ynet import YNET_PRESETS, YNetConfig, YNetModConfig
from .modeling_ynet import YNet, YNetMod
from .official import clean_official_state_dict


__all__ = ["checkpoint_filter_fn"]  # register_model appends the entry points

_ARCHITECTURES = {"ynet": (YNet, YNetConfig), "ynet_mod": (YNetMod, YNetModConfig)}
_TIMM_ONLY_KWARGS = ("num_classes", "global_pool", "in_chans")


def _cfg(preset: str, **kwargs):
    values = YNET_PRESETS[preset]
    return {
        "url": "",
        "num_classes": 0,
        "input_size": (6 + values["obs_len"], 416, 512),
        "mean": (0.0,),
        "std": (1.0,),
        "first_conv": None,
        "classifier": None,
        "license": "mit",
        "paper_name": "Motion Style Transfer: Modular Low-Rank Adaptation for Deep Motion Forecasting",
        "origin_url": "https://github.com/vita-epfl/motion-style-transfer",
        **kwargs,
    }


_ZOO_MODELS = {
    "ynet_sdd_trajnet": ("ynet", "sdd_shortterm"),
    "ynet_sdd_trajnet_192": ("ynet", "sdd_shortterm"),
    "ynet_mod_sdd_trajnet_192": ("ynet_mod", "sdd_shortterm"),
}
"""timm names of the trained zoo entries -> (architecture, preset the entry's config starts from)."""

default_cfgs = generate_default_cfgs(
    {
        **{f"{arch}_{preset}.untrained": _cfg(preset) for arch in _ARCHITECTURES for preset in YNET_PRESETS},
        **{
            f"{name}.peft_motion": _cfg(
                preset,
                file=str(zoo.zoo_dir() / name / zoo.WEIGHTS_NAME),
                input_size=(6 + YNET_PRESETS[preset]["obs_len"], 128, 128),
                license="apache-2.0",
                origin_url="model_zoo/" + name,
            )
            for name, (arch, preset) in _ZOO_MODELS.items()
        },
    }
)


def checkpoint_filter_fn(state_dict, model=None):
    """Accept the authors' key layout: unwrap ``state_dict``/``model`` wrappers and ``module.``/``model.`` prefixes,
    drop the segmentation network's keys."""
    return clean_official_state_dict(state_dict)


def _check_timm_kwargs(variant: str, config: YNetConfig, kwargs: dict) -> None:
    in_chans = kwargs.get("in_chans")
    expected = config.semantic_classes + config.obs_len
    if in_chans is not None and in_chans != expected:
        raise ValueError(
            f"{variant}: in_chans={in_chans} but the model takes semantic_classes + obs_len = {expected} channels; "
            "set semantic_classes / obs_len instead"
        )
    if kwargs.get("num_classes") not in (None, 0):
        raise ValueError(
            f"{variant}: num_classes has no meaning for Y-Net (it predicts heatmaps), got {kwargs['num_classes']}"
        )


def _create(arch: str, preset: str, pretrained: bool = False, variant: str | None = None, **kwargs):
    model_cls, config_cls = _ARCHITECTURES[arch]
    variant = variant or f"{arch}_{preset}"
    if kwargs.pop("features_only", False):
        raise TypeError(
            f"{variant}: features_only is not supported (Y-Net predicts heatmaps); "
            "the encoder's six feature maps are model.encode(scene, observed_maps)"
        )
    build_keys = ("pretrained_cfg", "pretrained_cfg_overlay", "cache_dir")
    build_kwargs = {key: kwargs.pop(key) for key in build_keys if key in kwargs}
    timm_kwargs = {key: kwargs.pop(key) for key in _TIMM_ONLY_KWARGS if key in kwargs}
    unknown = sorted(set(kwargs) - set(config_cls.from_preset(preset).to_dict()))
    if unknown:
        raise TypeError(
            f"{variant}() got unexpected keyword arguments {unknown}; they are no {config_cls.__name__} field"
        )
    if variant in _ZOO_MODELS:
        config = config_cls.from_pretrained(zoo.path(variant), **kwargs)
    else:
        config = config_cls.from_preset(preset, **kwargs)
    _check_timm_kwargs(variant, config, timm_kwargs)
    return build_model_with_cfg(
        lambda **_: model_cls(config),
        variant,
        pretrained,
        pretrained_filter_fn=checkpoint_filter_fn,
        kwargs_filter=_TIMM_ONLY_KWARGS,
        **build_kwargs,
    )


@register_model
def ynet_sdd_shortterm(pretrained=False, **kwargs) -> YNet:
    """Y-Net, SDD short-term (8 observed / 12 predicted at 2.5 fps, resize 0.25)."""
    return _create("ynet", "sdd_shortterm", pretrained, **kwargs)


@register_model
def ynet_sdd_longterm(pretrained=False, **kwargs) -> YNet:
    """Y-Net, SDD long-term (5 / 30 at 1 fps, waypoints 14 and 29, resize 0.25)."""
    return _create("ynet", "sdd_longterm", pretrained, **kwargs)


@register_model
def ynet_ind_shortterm(pretrained=False, **kwargs) -> YNet:
    """Y-Net, inD short-term (8 / 12 at 2.5 fps, resize 0.33)."""
    return _create("ynet", "ind_shortterm", pretrained, **kwargs)


@register_model
def ynet_ind_longterm(pretrained=False, **kwargs) -> YNet:
    """Y-Net, inD long-term (5 / 30 at 1 fps, waypoints 14 and 29, resize 0.33)."""
    return _create("ynet", "ind_longterm", pretrained, **kwargs)


@register_model
def ynet_mod_sdd_shortterm(pretrained=False, **kwargs) -> YNetMod:
    """Y-Net-Mod, SDD short-term."""
    return _create("ynet_mod", "sdd_shortterm", pretrained, **kwargs)


@register_model
def ynet_mod_sdd_longterm(pretrained=False, **kwargs) -> YNetMod:
    """Y-Net-Mod, SDD long-term."""
    return _create("ynet_mod", "sdd_longterm", pretrained, **kwargs)


@register_model
def ynet_mod_ind_shortterm(pretrained=False, **kwargs) -> YNetMod:
    """Y-Net-Mod, inD short-term."""
    return _create("ynet_mod", "ind_shortterm", pretrained, **kwargs)


@register_model
def ynet_mod_ind_longterm(pretrained=False, **kwargs) -> YNetMod:
    """Y-Net-Mod, inD long-term."""
    return _create("ynet_mod", "ind_longterm", pretrained, **kwargs)


@register_model
def ynet_sdd_trajnet(pretrained=False, **kwargs) -> YNet:
    """Y-Net trained by peft_motion on the SDD TrajNet pedestrians (crop 128 at resize 0.25; see the zoo card)."""
    return _create("ynet", "sdd_shortterm", pretrained, variant="ynet_sdd_trajnet", **kwargs)


@register_model
def ynet_sdd_trajnet_192(pretrained=False, **kwargs) -> YNet:
    """``ynet_sdd_trajnet`` continued on 192-px crops (the real cyclist benchmark's input; see the zoo card)."""
    return _create("ynet", "sdd_shortterm", pretrained, variant="ynet_sdd_trajnet_192", **kwargs)


@register_model
def ynet_mod_sdd_trajnet_192(pretrained=False, **kwargs) -> YNetMod:
    """Y-Net-Mod trained by peft_motion on the SDD TrajNet pedestrians, 128-px then 192-px crops (see the zoo card)."""
    return _create("ynet_mod", "sdd_shortterm", pretrained, variant="ynet_mod_sdd_trajnet_192", **kwargs)
