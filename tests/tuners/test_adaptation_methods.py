"""prepare_for_adaptation (the paper's baselines), load_official (the authors' adapters), mixed-style serving."""

from __future__ import annotations

import copy

import pytest
import torch
from peft import PeftModel
from tuner_cases import TINY_YNET, tiny_vit, tiny_ynet, tiny_ynet_mod

import peft_motion
from peft_motion import YNet, YNetConfig, YNetMod, YNetModConfig, load_official, prepare_for_adaptation


def trainable_names(model) -> list[str]:
    return [name for name, p in model.named_parameters() if p.requires_grad]


@pytest.mark.parametrize(
    ("method", "kwargs", "allowed"),
    [
        ("full", {}, ("",)),
        ("encoder", {}, ("encoder.",)),
        ("module", {"groups": ["scene", "fusion"]}, ("encoder.scene_stages.", "encoder.fusion_stages.")),
        ("head", {}, ("goal_decoder.predictor.", "traj_decoder.predictor.")),
    ],
)
def test_freezing_methods_train_exactly_their_modules(method, kwargs, allowed):
    model, summary = prepare_for_adaptation(tiny_ynet_mod(), method, verbose=False, **kwargs)
    names = trainable_names(model)
    assert names and all(name.startswith(allowed) for name in names)
    expected = sum(p.numel() for n, p in model.named_parameters() if n.startswith(allowed))
    assert summary.trainable == expected and summary.total == sum(p.numel() for p in model.parameters())


def test_full_fine_tuning_trains_everything():
    _model, summary = prepare_for_adaptation(tiny_ynet(), "full", verbose=False)
    assert summary.trainable == summary.total


def test_bias_tuning_trains_only_biases():
    model, summary = prepare_for_adaptation(tiny_ynet(), "bias", verbose=False)
    names = trainable_names(model)
    assert names and all(name.endswith(".bias") for name in names)
    assert summary.trainable == sum(p.numel() for n, p in model.named_parameters() if n.endswith(".bias"))


def test_norm_tuning_on_the_vit_with_its_head():
    model, _summary = prepare_for_adaptation(tiny_vit(), "norm", extra_trainable=["head"], verbose=False)
    names = trainable_names(model)
    assert "head.weight" in names and "blocks.0.norm1.weight" in names and "norm.bias" in names
    assert not any(".attn.qkv." in name or ".mlp." in name for name in names)


def test_norm_tuning_on_ynet_explains_there_is_nothing_to_tune():
    with pytest.raises(ValueError, match="no BatchNorm/LayerNorm"):
        prepare_for_adaptation(tiny_ynet(), "norm", verbose=False)


def test_module_tuning_of_a_single_vit_block():
    model, _ = prepare_for_adaptation(tiny_vit(), "module", groups=["blocks.1"], verbose=False)
    assert {name.split(".")[0] + "." + name.split(".")[1] for name in trainable_names(model)} == {"blocks.1"}


@pytest.mark.parametrize(("method", "prefix"), [("mosa", "mosa_"), ("parallel", "parallel_")])
def test_peft_methods_return_a_peft_model_and_print_one_summary_line(method, prefix, capsys):
    model, summary = prepare_for_adaptation(tiny_ynet_mod(), method, groups=["agent"])
    assert isinstance(model, PeftModel)
    assert all(prefix in name for name in trainable_names(model))
    assert summary.modules == model.base_model.targeted_module_names
    printed = capsys.readouterr().out.strip().splitlines()
    assert len(printed) == 1 and printed[0].startswith(f"{method}: trainable {summary.trainable:,} / ")


def test_unknown_method_and_stray_arguments_are_refused():
    with pytest.raises(ValueError, match="valid: mosa, full"):
        prepare_for_adaptation(tiny_ynet(), "lora")
    with pytest.raises(TypeError, match="no config arguments"):
        prepare_for_adaptation(tiny_ynet(), "encoder", r=3)


# ---- the authors' adapters -------------------------------------------------------------------------------------


def loralib_reference(base: torch.nn.Module, adapter: dict[str, torch.Tensor], r: int) -> torch.nn.Module:
    """The authors' model, rebuilt independently: loralib's Conv2d uses W + (lora_B @ lora_A).view(W.shape) / r."""
    reference = copy.deepcopy(base)
    modules = dict(reference.named_modules())
    for key, lora_a in adapter.items():
        if key.endswith(".lora_A"):
            conv = modules[key.removesuffix(".lora_A")]
            lora_b = adapter[key.removesuffix("A") + "B"]
            conv.weight.data += (lora_b @ lora_a).view(conv.weight.shape) * (1.0 / r)
        elif key.endswith(".parallel_layer.weight"):
            modules[key.removesuffix(".parallel_layer.weight")].weight.data += lora_a
    return reference


def official_files(tmp_path, method: str, r: int = 2):
    torch.manual_seed(3)
    base = tiny_ynet().eval()
    torch.save(base.state_dict(), tmp_path / "sdd__ynet__ped.pt")
    adapter = {}
    for name, module in base.named_modules():
        if name.startswith("encoder.") and isinstance(module, torch.nn.Conv2d):
            c_out, c_in, k, _ = module.weight.shape
            if method == "mosa":
                adapter[f"{name}.lora_A"] = torch.randn(r * k, c_in * k) * 0.1
                adapter[f"{name}.lora_B"] = torch.randn(c_out * k, r * k) * 0.1
            else:
                adapter[f"{name}.parallel_layer.weight"] = torch.randn_like(module.weight) * 0.05
    torch.save(adapter, tmp_path / "adapter.pt")
    return base, adapter


@pytest.mark.parametrize("method", ["mosa", "parallel"])
def test_load_official_reproduces_the_authors_model(tmp_path, method):
    base, adapter = official_files(tmp_path, method)
    config = YNetConfig(**TINY_YNET)
    model = load_official(tmp_path / "sdd__ynet__ped.pt", tmp_path / "adapter.pt", config=config)
    assert isinstance(model, PeftModel) and model.peft_config["default"].peft_type.value == method.upper()
    reference = loralib_reference(base, adapter, r=2).eval()
    scene, maps = torch.rand(1, 2, 32, 32), torch.rand(3, 2, 32, 32)
    expected = reference(scene, maps).goal_logits
    assert (expected - base(scene, maps).goal_logits).abs().max() > 1e-4
    torch.testing.assert_close(model(scene, maps).goal_logits, expected, rtol=1e-4, atol=1e-5)


def test_load_official_without_adapter_gives_the_plain_model(tmp_path):
    base, _ = official_files(tmp_path, "mosa")
    model = load_official(tmp_path / "sdd__ynet__ped.pt", config=YNetConfig(**TINY_YNET))
    assert type(model) is YNet
    scene, maps = torch.rand(1, 2, 32, 32), torch.rand(2, 2, 32, 32)
    torch.testing.assert_close(model(scene, maps).goal_logits, base(scene, maps).goal_logits)


def test_load_official_refuses_an_adapter_for_another_base_and_leaves_it_unchanged(tmp_path):
    _, adapter = official_files(tmp_path, "mosa")
    other = YNet(YNetConfig(**{**TINY_YNET, "encoder_channels": (8, 8, 8, 8, 8)}))
    before = {k: v.clone() for k, v in other.state_dict().items()}
    with pytest.raises(ValueError, match="wrong base for the adapter"):
        load_official(other, adapter)
    assert other.state_dict().keys() == before.keys() and not hasattr(other, "peft_config")


def test_load_official_refuses_files_that_are_no_adapter(tmp_path):
    base, _ = official_files(tmp_path, "mosa")
    with pytest.raises(ValueError, match="no MoSA/PA adapter weights"):
        load_official(base, {"goal_decoder.predictor.weight": torch.zeros(1)})


# ---- mixed-style serving ---------------------------------------------------------------------------------------


def test_one_base_serves_a_batch_that_mixes_agent_styles():
    torch.manual_seed(0)
    model = peft_motion.prepare_for_adaptation(
        YNetMod(YNetModConfig(**TINY_YNET)), "mosa", groups=["agent"], adapter_name="pedestrian",
        init_weights=False, verbose=False,
    )[0]  # fmt: skip
    model.add_adapter("cyclist", peft_motion.MoSAConfig(groups=["agent"], init_weights=False))
    model.add_adapter("truck", peft_motion.MoSAConfig(groups=["agent", "fusion"], init_weights=False))
    model.eval()
    scene, maps = torch.rand(1, 2, 32, 32), torch.rand(4, 2, 32, 32)
    styles = ["truck", "pedestrian", "__base__", "cyclist"]
    single = {}
    for style in ("pedestrian", "cyclist", "truck"):
        model.set_adapter(style)
        single[style] = model.predict(scene, maps, num_goals=3, generator=torch.Generator().manual_seed(0))
    with model.disable_adapter():
        single["__base__"] = model.predict(scene, maps, num_goals=3, generator=torch.Generator().manual_seed(0))
    with model.mixed_adapter_batch(styles):
        mixed = model.predict(scene, maps, num_goals=3, generator=torch.Generator().manual_seed(0))
    for i, style in enumerate(styles):
        torch.testing.assert_close(mixed.goal_logits[i], single[style].goal_logits[i], rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(mixed.trajectories[i], single[style].trajectories[i], rtol=1e-4, atol=1e-3)
    assert (single["truck"].goal_logits - single["cyclist"].goal_logits).abs().max() > 1e-4
