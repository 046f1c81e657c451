"""Issue 10, item 3: a failed adapter load leaves the model exactly as before (modules, peft_config, state dict);
a MoSA folder loads as MoSA or is refused."""

import json

import pytest
import torch
from peft import PeftModel, get_peft_model
from peft.tuners.tuners_utils import BaseTunerLayer
from safetensors.torch import save_file

from peft_motion import MoSAConfig, YNet, YNetConfig


CHANNELS = {"encoder_channels": [4, 4, 8, 8, 8], "decoder_channels": [8, 8, 8, 4, 4]}


def base():
    torch.manual_seed(0)
    return YNet(YNetConfig.from_preset("sdd_shortterm", **CHANNELS))


def snapshot(model):
    return (
        [(name, type(module)) for name, module in model.named_modules()],
        {k: v.detach().clone() for k, v in model.state_dict().items()},
        sorted(getattr(model, "peft_config", {}) or {}),
    )


def assert_same(model, before):
    modules, state, configs = before
    assert [(name, type(module)) for name, module in model.named_modules()] == modules
    after = model.state_dict()
    assert after.keys() == state.keys() and all(torch.equal(after[k], state[k]) for k in state)
    assert sorted(getattr(model, "peft_config", {}) or {}) == configs


@pytest.fixture
def adapter(tmp_path):
    model = get_peft_model(base(), MoSAConfig(r=1, groups=["encoder"], init_weights=False))
    model.save_pretrained(tmp_path / "good")
    return tmp_path / "good"


def _broken(adapter, tmp_path, name, how):
    folder = tmp_path / name
    folder.mkdir()
    (folder / "adapter_config.json").write_text((adapter / "adapter_config.json").read_text())
    how(folder)
    return folder


BREAKS = {
    "no weights file": lambda folder: None,
    "pickled .bin only": lambda folder: torch.save({"x": torch.zeros(1)}, folder / "adapter_model.bin"),
    "none of the adapter's keys": lambda folder: save_file(
        {"unrelated.weight": torch.zeros(2)}, str(folder / "adapter_model.safetensors")
    ),
}


@pytest.mark.parametrize("how", sorted(BREAKS))
def test_failed_load_adapter_leaves_the_peft_model_as_it_was(adapter, tmp_path, how):
    served = PeftModel.from_pretrained(base(), adapter, adapter_name="cyclist")
    bad = _broken(adapter, tmp_path, "bad", BREAKS[how])
    before = snapshot(served)
    with pytest.raises((ValueError, OSError, RuntimeError)):
        served.load_adapter(bad, adapter_name="bad")
    assert_same(served, before)
    assert "bad" not in served.peft_config


@pytest.mark.parametrize("how", sorted(BREAKS))
def test_failed_from_pretrained_leaves_a_fresh_base_untouched(adapter, tmp_path, how):
    model = base()
    bad = _broken(adapter, tmp_path, "bad", BREAKS[how])
    before = snapshot(model)
    with pytest.raises((ValueError, OSError, RuntimeError)):
        PeftModel.from_pretrained(model, bad)
    assert_same(model, before)
    assert not any(isinstance(m, BaseTunerLayer) for m in model.modules()) and not hasattr(model, "peft_config")


def test_a_mosa_folder_whose_config_says_lora_is_refused(adapter, tmp_path):
    folder = _broken(adapter, tmp_path, "lora", lambda f: None)
    config = json.loads((adapter / "adapter_config.json").read_text())
    lora = {"peft_type": "LORA", "r": 1, "target_modules": config["target_modules"], "base_model_name_or_path": None}
    (folder / "adapter_config.json").write_text(json.dumps(lora))
    (folder / "adapter_model.safetensors").write_bytes((adapter / "adapter_model.safetensors").read_bytes())
    model = base()
    before = snapshot(model)
    with pytest.raises(ValueError, match=r"says peft_type 'LORA', but .* holds \['MOSA'\] parameters"):
        PeftModel.from_pretrained(model, folder)
    assert_same(model, before)


def test_get_peft_model_with_a_conv_and_a_relu_leaves_the_base_untouched():
    model = base()
    before = snapshot(model)
    with pytest.raises(TypeError, match="ReLU"):
        get_peft_model(model, MoSAConfig(target_modules=["encoder.stages.0.0", "encoder.stages.0.1"]))
    assert_same(model, before)


def test_the_good_adapter_still_loads(adapter):
    served = PeftModel.from_pretrained(base(), adapter)
    assert any(isinstance(m, BaseTunerLayer) for m in served.modules())
