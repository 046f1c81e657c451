"""timm registration of every Y-Net / Y-Net-Mod preset and the authors'-layout checkpoint filter."""

import pytest
import timm
import torch
from ynet_testing import PRESETS, TINY_CHANNELS, tiny_model

from peft_motion import YNet, YNetConfig, YNetMod, YNetModConfig
from peft_motion.models.ynet import checkpoint_filter_fn


ARCHITECTURES = {"ynet": (YNet, YNetConfig), "ynet_mod": (YNetMod, YNetModConfig)}


def test_every_preset_is_listed():
    assert set(timm.list_models("ynet*")) >= {f"{a}_{p}" for a in ARCHITECTURES for p in PRESETS}


@pytest.mark.parametrize("preset", PRESETS)
def test_timm_builds_every_preset_with_its_config(kind, preset):
    model_cls, config_cls = ARCHITECTURES[kind]
    model = timm.create_model(f"{kind}_{preset}")
    assert type(model) is model_cls
    assert model.config.to_dict() == config_cls.from_preset(preset).to_dict()
    assert model.pretrained_cfg["architecture"] == f"{kind}_{preset}"
    assert model.pretrained_cfg["first_conv"] is None and model.pretrained_cfg["classifier"] is None


def test_timm_kwargs_override_config_fields():
    model = timm.create_model("ynet_ind_longterm", num_goals=5, **TINY_CHANNELS)
    assert model.config.num_goals == 5 and model.config.encoder_channels == [4, 4, 8, 8, 8]
    assert model.config.resize_factor == 0.33


def test_pretrained_overlay_loads_the_authors_layout(tmp_path, kind):
    source = tiny_model(kind, "sdd_longterm", seed=9)
    state = {f"module.{k}": v for k, v in source.state_dict().items()}
    state["module.semantic_segmentation.decoder.weight"] = torch.zeros(4)
    path = tmp_path / "sdd__ynet__ped.pt"
    torch.save(state, path)
    model = timm.create_model(
        f"{kind}_sdd_longterm", pretrained=True, pretrained_cfg_overlay={"file": str(path)}, **TINY_CHANNELS
    )
    reference = source.state_dict()
    assert all(torch.equal(model.state_dict()[k], reference[k]) for k in reference)


def test_checkpoint_filter_keeps_own_layout_unchanged():
    state = tiny_model("ynet").state_dict()
    assert checkpoint_filter_fn(state).keys() == state.keys()


def test_wrong_in_chans_and_num_classes_are_rejected():
    with pytest.raises(ValueError, match="in_chans=3 but the model takes semantic_classes \\+ obs_len = 14"):
        timm.create_model("ynet_sdd_shortterm", in_chans=3)
    with pytest.raises(ValueError, match="num_classes has no meaning"):
        timm.create_model("ynet_mod_sdd_shortterm", num_classes=1000)
    assert timm.create_model("ynet_sdd_longterm", in_chans=11, **TINY_CHANNELS).config.obs_len == 5


def test_unknown_kwargs_and_features_only_are_refused():
    with pytest.raises(TypeError, match=r"unexpected keyword arguments \['pred_length'\]"):
        timm.create_model("ynet_sdd_shortterm", pred_length=30)
    with pytest.raises(TypeError, match="features_only is not supported.*model.encode"):
        timm.create_model("ynet_mod_sdd_shortterm", features_only=True)
