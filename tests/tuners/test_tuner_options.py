"""Config options beyond the battery: bias training, modules_to_save, Gaussian init, several adapters' layouts."""

from __future__ import annotations

import pytest
import torch
from peft import PeftModel, get_peft_model
from safetensors.torch import load_file
from tuner_cases import tiny_ynet, ynet_inputs

from peft_motion import MoSAConfig


def trainable_names(model) -> set[str]:
    return {name for name, p in model.named_parameters() if p.requires_grad}


def test_bias_mosa_only_trains_and_saves_the_adapted_layers_biases(tmp_path):
    model = get_peft_model(tiny_ynet(), MoSAConfig(groups=["stage0"], bias="mosa_only"))
    biases = {name for name in trainable_names(model) if name.endswith("bias")}
    assert biases == {"base_model.model.encoder.stages.0.0.base_layer.bias"}
    model.save_pretrained(tmp_path)
    assert "base_model.model.encoder.stages.0.0.base_layer.bias" in load_file(tmp_path / "adapter_model.safetensors")


def test_bias_all_trains_every_bias_like_the_authors_vit_setting():
    model = get_peft_model(tiny_ynet(), MoSAConfig(groups=["stage0"], bias="all"))
    all_biases = {name for name, _ in model.named_parameters() if name.endswith(".bias")}
    assert all_biases and all_biases <= trainable_names(model)


def test_only_one_adapter_may_train_biases():
    model = get_peft_model(tiny_ynet(), MoSAConfig(groups=["stage0"], bias="all"))
    with pytest.raises(ValueError, match="only 1 adapter with bias"):
        model.add_adapter("other", MoSAConfig(groups=["stage1"]))


def test_modules_to_save_are_trained_saved_and_restored(tmp_path):
    torch.manual_seed(0)
    config = MoSAConfig(groups=["encoder"], modules_to_save=["goal_decoder.predictor"], init_weights=False)
    model = get_peft_model(tiny_ynet(), config)
    assert any("goal_decoder.predictor" in name for name in trainable_names(model))
    with torch.no_grad():
        model.base_model.model.goal_decoder.predictor.modules_to_save["default"].bias.add_(1.0)
    model.eval()
    inputs = ynet_inputs(torch.Generator().manual_seed(1))
    expected = model(*inputs).goal_logits
    model.save_pretrained(tmp_path)
    torch.manual_seed(0)
    loaded = PeftModel.from_pretrained(tiny_ynet(), tmp_path).eval()
    torch.testing.assert_close(loaded(*inputs).goal_logits, expected)


def test_gaussian_init_draws_a_with_std_one_over_r_and_keeps_identity():
    torch.manual_seed(0)
    model = get_peft_model(tiny_ynet(), MoSAConfig(r=4, groups=["encoder"], init_weights="gaussian"))
    a = torch.cat([p.flatten() for n, p in model.named_parameters() if "mosa_A" in n])
    b = torch.cat([p.flatten() for n, p in model.named_parameters() if "mosa_B" in n])
    assert a.std().item() == pytest.approx(0.25, rel=0.1)
    assert torch.count_nonzero(b) == 0


def test_adapters_with_different_layouts_share_a_layer():
    model = get_peft_model(tiny_ynet(), MoSAConfig(groups=["stage0"], init_weights=False))
    model.add_adapter("factorized", MoSAConfig(groups=["stage0"], conv_layout="factorized", init_weights=False))
    layer = model.base_model.model.encoder.stages[0][0]
    assert layer.conv_layout == {"default": "kernel", "factorized": "factorized"}
    assert layer.mosa_A["factorized"].ndim == 4 and layer.mosa_A["default"].ndim == 2
    model.eval()
    inputs = ynet_inputs(torch.Generator().manual_seed(1))
    model.set_adapter("factorized")
    unmerged = model(*inputs).goal_logits
    model.merge_adapter()
    torch.testing.assert_close(model(*inputs).goal_logits, unmerged, rtol=1e-4, atol=1e-5)


def test_saving_a_wrapped_ynet_saves_its_base_weights_with_a_warning(tmp_path):
    from peft import get_peft_model

    from peft_motion import MoSAConfig, YNet, YNetConfig

    torch.manual_seed(0)
    ynet = YNet(
        YNetConfig.from_preset("sdd_shortterm", encoder_channels=[4, 4, 8, 8, 8], decoder_channels=[8, 8, 8, 4, 4])
    )
    base_state = {k: v.clone() for k, v in ynet.state_dict().items()}
    model = get_peft_model(ynet, MoSAConfig(r=1, groups=["encoder"]))
    with pytest.warns(UserWarning, match="wrapped by PEFT; saving its base weights without the adapters"):
        ynet.save_pretrained(tmp_path / "base")
    reloaded = YNet.from_pretrained(tmp_path / "base")
    assert reloaded.state_dict().keys() == base_state.keys()
    torch.testing.assert_close(reloaded.state_dict(), base_state)
    assert any("mosa_A" in key for key in model.state_dict())  # the live model keeps its adapters
    model.merge_adapter()
    with pytest.raises(ValueError, match="adapters are merged"):
        ynet.save_pretrained(tmp_path / "merged")


def test_save_pretrained_writes_the_package_card_with_a_portable_base_name(tmp_path, monkeypatch):
    from peft_motion import YNet, YNetConfig, zoo
    from peft_motion.tuners.cards import portable_base_name

    channels = {"encoder_channels": [4, 4, 8, 8, 8], "decoder_channels": [8, 8, 8, 4, 4]}
    YNet(YNetConfig.from_preset("sdd_shortterm", **channels)).save_pretrained(tmp_path / "zoo" / "ynet_tiny")
    monkeypatch.setenv(zoo.ZOO_ENV, str(tmp_path / "zoo"))
    assert portable_base_name(str(tmp_path / "zoo" / "ynet_tiny")) == "ynet_tiny"
    assert portable_base_name("someone/ynet-sdd") == "someone/ynet-sdd"
    assert portable_base_name(str(tmp_path)) is None and portable_base_name(None) is None
    model = get_peft_model(zoo.load("ynet_tiny"), MoSAConfig(r=1, groups=["encoder"]), adapter_name="cyclist")
    model.add_adapter("skater", MoSAConfig(r=2, groups=["encoder"]))
    model.save_pretrained(tmp_path / "adapters")
    for name, rank in (("cyclist", 1), ("skater", 2)):
        card = (tmp_path / "adapters" / name / "README.md").read_text()
        assert "base_model: ynet_tiny" in card and str(tmp_path) not in card and f"| r | `{rank}` |" in card
        assert 'peft_motion.zoo.load("ynet_tiny")' in card
    assert "cyclist/README.md" in (tmp_path / "adapters" / "README.md").read_text()


@pytest.mark.parametrize("conv_layout", ["kernel", "factorized"])
def test_add_weighted_adapter_cat_blends_the_deltas_exactly(conv_layout):
    from peft_motion.tuners.mosa.layer import MoSALayer

    torch.manual_seed(0)
    model = get_peft_model(
        tiny_ynet(), MoSAConfig(r=1, groups=["encoder"], init_weights=False, conv_layout=conv_layout), "cyclist"
    )
    model.add_adapter(
        "skater", MoSAConfig(r=2, mosa_alpha=4.0, groups=["encoder"], init_weights=False, conv_layout=conv_layout)
    )
    model.add_weighted_adapter(["cyclist", "skater"], [0.5, 0.25], "blend", combination_type="cat")
    layers = [m for m in model.modules() if isinstance(m, MoSALayer)]
    assert layers and all(m.r["blend"] == 3 for m in layers)
    for layer in layers:
        expected = 0.5 * layer.get_delta_weight("cyclist") + 0.25 * layer.get_delta_weight("skater")
        torch.testing.assert_close(layer.get_delta_weight("blend"), expected, rtol=1e-5, atol=1e-6)
    inputs = ynet_inputs(torch.Generator().manual_seed(0))
    model.eval()
    model.set_adapter("blend")
    blended = model(*inputs).goal_logits
    merged = model.merge_and_unload(adapter_names=["blend"])
    torch.testing.assert_close(merged(*inputs).goal_logits, blended, rtol=1e-4, atol=1e-5)


def test_add_weighted_adapter_linear_and_bad_requests():
    torch.manual_seed(0)
    model = get_peft_model(tiny_ynet(), MoSAConfig(r=2, groups=["encoder"], init_weights=False), "a")
    model.add_adapter("b", MoSAConfig(r=2, groups=["encoder"], init_weights=False))
    model.add_weighted_adapter(["a", "b"], [1.0, 1.0], "ab", combination_type="linear")
    assert model.peft_config["ab"].r == 2
    model.add_adapter("c", MoSAConfig(r=3, groups=["encoder"]))
    with pytest.raises(ValueError, match="needs equal ranks"):
        model.add_weighted_adapter(["a", "c"], [0.5, 0.5], "ac", combination_type="linear")
    with pytest.raises(ValueError, match="unknown \\['zz'\\]"):
        model.add_weighted_adapter(["a", "zz"], [0.5, 0.5], "azz")
    model.add_adapter("d", MoSAConfig(r=1, groups=["stage0"]))
    with pytest.raises(ValueError, match="differ in"):
        model.add_weighted_adapter(["a", "d"], [0.5, 0.5], "ad")


def test_add_weighted_adapter_cat_is_exact_on_fused_qkv_layers():
    from tuner_cases import tiny_vit

    from peft_motion.tuners.mosa.layer import Linear as MoSALinear

    torch.manual_seed(0)
    config = {"target_modules": ["qkv"], "init_weights": False}
    model = get_peft_model(tiny_vit(), MoSAConfig(r=2, **config), "a")
    model.add_adapter("b", MoSAConfig(r=1, **config))
    model.add_weighted_adapter(["a", "b"], [0.3, 0.7], "ab")
    layers = [m for m in model.modules() if isinstance(m, MoSALinear)]
    assert layers and all(m.qkv_parts["ab"] == (0, 2) for m in layers)
    for layer in layers:
        expected = 0.3 * layer.get_delta_weight("a") + 0.7 * layer.get_delta_weight("b")
        torch.testing.assert_close(layer.get_delta_weight("ab"), expected, rtol=1e-5, atol=1e-6)
