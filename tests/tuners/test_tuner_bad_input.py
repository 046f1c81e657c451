"""Bad input gives a clear error and leaves the base model exactly as it was."""

from __future__ import annotations

import pytest
import torch
from peft import LoraConfig, PeftModel, get_peft_model
from peft.tuners.tuners_utils import BaseTunerLayer
from tuner_cases import TINY_YNET, tiny_ynet, tiny_ynet_mod

import peft_motion
from peft_motion import MoSAConfig, ParallelConfig


def snapshot(model):
    return {k: v.detach().clone() for k, v in model.state_dict().items()}, [type(m) for m in model.modules()]


def assert_unchanged(model, before):
    state, types = before
    assert [type(m) for m in model.modules()] == types
    assert not any(isinstance(m, BaseTunerLayer) for m in model.modules())
    assert not hasattr(model, "peft_config")
    after = model.state_dict()
    assert after.keys() == state.keys() and all(torch.equal(after[k], state[k]) for k in state)


def saved_adapter(tmp_path, config=None, make=tiny_ynet):
    model = get_peft_model(make(), config or MoSAConfig(groups=["encoder"], init_weights=False))
    model.save_pretrained(tmp_path)
    return tmp_path


@pytest.mark.parametrize(
    ("config", "error", "message"),
    [
        (MoSAConfig(groups=["stage9"]), ValueError, "covers no"),
        (MoSAConfig(groups=["scene"]), ValueError, "Unknown group"),
        (MoSAConfig(target_modules=["no_such_module"]), ValueError, "not found"),
        (MoSAConfig(target_modules=["encoder.stages.0.1"]), TypeError, "ReLU"),
        (ParallelConfig(target_modules=["goal_decoder.predictor", "encoder.stages.1"]), TypeError, "Sequential"),
    ],
    ids=[
        "group-matching-nothing",
        "group-of-another-model",
        "target-matching-nothing",
        "unsupported-layer",
        "pa-on-a-container",
    ],
)
def test_bad_targets_raise_and_leave_the_base_unchanged(config, error, message):
    model = tiny_ynet()
    before = snapshot(model)
    with pytest.raises(error, match=message):
        get_peft_model(model, config)
    assert_unchanged(model, before)


def test_adapter_folder_for_another_base_is_refused_before_injection(tmp_path):
    folder = saved_adapter(tmp_path)
    other = peft_motion.YNet(peft_motion.YNetConfig(**{**TINY_YNET, "encoder_channels": (8, 8, 8, 8, 8)}))
    before = snapshot(other)
    with pytest.raises(ValueError, match=r"encoder\.stages\.0\.0.*saved for another base model"):
        PeftModel.from_pretrained(other, folder)
    assert_unchanged(other, before)


def test_adapter_for_modules_the_base_lacks_is_refused(tmp_path):
    folder = saved_adapter(tmp_path, MoSAConfig(groups=["agent"], init_weights=False), make=tiny_ynet_mod)
    model = tiny_ynet()
    before = snapshot(model)
    with pytest.raises(ValueError, match="motion_stages.*does not have"):
        PeftModel.from_pretrained(model, folder)
    assert_unchanged(model, before)


def test_corrupted_safetensors_file_is_reported_and_changes_nothing(tmp_path):
    folder = saved_adapter(tmp_path)
    weights = folder / "adapter_model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    model = tiny_ynet()
    before = snapshot(model)
    with pytest.raises(ValueError, match="corrupted or truncated"):
        PeftModel.from_pretrained(model, folder)
    assert_unchanged(model, before)


@pytest.mark.parametrize(
    ("config", "loader", "message"),
    [
        (LoraConfig(target_modules=["encoder.stages.0.0"]), MoSAConfig, "'LORA', not 'MOSA'"),
        (ParallelConfig(groups=["encoder"]), MoSAConfig, "'PARALLEL', not 'MOSA'"),
        (MoSAConfig(groups=["encoder"]), ParallelConfig, "'MOSA', not 'PARALLEL'"),
    ],
)
def test_adapter_config_of_another_peft_type_is_refused(tmp_path, config, loader, message):
    folder = saved_adapter(tmp_path, config)
    with pytest.raises(TypeError, match=message):
        loader.from_pretrained(folder)
