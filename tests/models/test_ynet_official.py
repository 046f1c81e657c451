"""Loading checkpoints in the authors' key layout (torch.save'd state dicts, pickled modules)."""

import pytest
import torch
from ynet_testing import PRESETS, make_batch, tiny_model

from peft_motion import YNet, YNetMod, YNetModConfig
from peft_motion.models.ynet import YNetPreTrainedModel
from peft_motion.models.ynet.official import clean_official_state_dict, infer_config_kwargs


def _authors_layout(model, prefix=""):
    """The model's state dict as the authors' YNetTorch saves it: plus a segmentation network's keys."""
    state = {prefix + k: v.clone() for k, v in model.state_dict().items()}
    state[prefix + "semantic_segmentation.encoder.conv1.weight"] = torch.randn(64, 3, 7, 7)
    state[prefix + "semantic_segmentation.segmentation_head.0.bias"] = torch.randn(6)
    return state


@pytest.mark.parametrize("prefix", ["", "module.", "model."])
def test_official_state_dict_file_loads_with_identical_outputs(tmp_path, kind, prefix):
    model = tiny_model(kind, "ind_longterm", seed=5)
    path = tmp_path / "inD__ynet__ped.pt"
    torch.save(_authors_layout(model, prefix), path)
    loaded = type(model).from_official_checkpoint(path, preset="ind_longterm")
    batch = make_batch(model)
    expected = model(batch["scene"], batch["observed_maps"], batch["future"])
    got = loaded(batch["scene"], batch["observed_maps"], batch["future"])
    assert torch.equal(expected.goal_logits, got.goal_logits)
    assert torch.equal(expected.traj_logits, got.traj_logits)
    assert not loaded.training
    assert loaded.config.resize_factor == 0.33 and loaded.config.waypoints == [14, 29]


@pytest.mark.parametrize("preset", PRESETS)
def test_architecture_is_inferred_from_shapes(kind, preset):
    model = tiny_model(kind, preset)
    with pytest.warns(UserWarning, match="taken from preset"):
        loaded = YNetPreTrainedModel.from_official_checkpoint(_authors_layout(model))
    assert type(loaded) is type(model)
    for field in ("obs_len", "pred_len", "waypoints", "encoder_channels", "decoder_channels", "semantic_classes"):
        assert getattr(loaded.config, field) == getattr(model.config, field), field
    if kind == "ynet_mod":
        assert loaded.config.n_fusion == 2


def test_infer_config_reads_full_size_channels():
    shapes = infer_config_kwargs(YNetMod(YNetModConfig.from_preset("sdd_longterm")).state_dict())
    assert shapes == {
        "semantic_classes": 6,
        "obs_len": 5,
        "pred_len": 30,
        "num_waypoints": 2,
        "encoder_channels": [32, 32, 64, 64, 64],
        "decoder_channels": [64, 64, 64, 32, 32],
        "n_fusion": 2,
    }


def test_clean_state_dict_unwraps_and_drops_segmentation():
    weight = torch.zeros(1)
    cleaned = clean_official_state_dict(
        {"state_dict": {"module.encoder.stages.0.0.weight": weight, "semantic_segmentation.x": weight, "step": 3}}
    )
    assert cleaned == {"encoder.stages.0.0.weight": weight}


def test_checkpoint_of_the_other_architecture_is_rejected():
    state = _authors_layout(tiny_model("ynet_mod"))
    with pytest.raises(ValueError, match=r"the checkpoint is a Y-Net-Mod.*use YNetMod.from_official_checkpoint"):
        YNet.from_official_checkpoint(state, preset="sdd_shortterm")
    with pytest.raises(ValueError, match=r"the checkpoint is a Y-Net \(encoder.stages.\*\).*use YNet\."):
        YNetMod.from_official_checkpoint(_authors_layout(tiny_model("ynet")), preset="sdd_shortterm")


def test_config_that_does_not_match_the_shapes_is_reported_key_by_key():
    state = _authors_layout(tiny_model("ynet", "sdd_longterm"))
    with pytest.raises(ValueError, match=r"shape mismatches: .*goal_decoder.predictor.bias \(30,\) vs model \(12,\)"):
        YNet.from_official_checkpoint(state, config=tiny_model("ynet").config)


def test_missing_and_adapter_keys_are_reported():
    state = _authors_layout(tiny_model("ynet"))
    del state["traj_decoder.predictor.bias"]
    state["encoder.stages.0.0.lora_A"] = torch.zeros(3, 42)
    with pytest.raises(ValueError, match=r"missing 1 keys: traj_decoder.predictor.bias.*unexpected 1 keys \(adapter"):
        YNet.from_official_checkpoint(state, preset="sdd_shortterm")


def test_a_file_that_is_no_ynet_checkpoint_is_rejected(tmp_path):
    path = tmp_path / "other.pt"
    torch.save({"backbone.weight": torch.zeros(2)}, path)
    with pytest.raises(ValueError, match="has no 'goal_decoder.decoder.0.0.weight'"):
        YNet.from_official_checkpoint(path)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        YNet.from_official_checkpoint(tmp_path / "missing.pt")


def test_pickled_module_needs_the_explicit_opt_in(tmp_path):
    model = tiny_model("ynet", seed=2)
    path = tmp_path / "whole_module.pt"
    torch.save(model, path)
    with pytest.raises(ValueError, match="allow_pickle=True"):
        YNet.from_official_checkpoint(path, preset="sdd_shortterm")
    with pytest.warns(UserWarning, match="weights_only=False") as caught:
        loaded = YNet.from_official_checkpoint(path, allow_pickle=True, preset="sdd_shortterm")
    assert [w.filename for w in caught] == [__file__]  # the warning points at the caller's line
    batch = make_batch(model)
    assert torch.equal(
        model(**{k: batch[k] for k in ("scene", "observed_maps")}).goal_logits,
        loaded(batch["scene"], batch["observed_maps"]).goal_logits,
    )


def test_safetensors_checkpoint_loads(tmp_path):
    from safetensors.torch import save_file

    model = tiny_model("ynet_mod", "sdd_shortterm", seed=4)
    path = tmp_path / "converted.safetensors"
    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, path)
    loaded = YNetMod.from_official_checkpoint(path, preset="sdd_shortterm")
    assert all(torch.equal(loaded.state_dict()[k], v) for k, v in model.state_dict().items())


def test_config_of_the_wrong_class_is_rejected():
    state = _authors_layout(tiny_model("ynet_mod"))
    with pytest.raises(TypeError, match="config must be a YNetModConfig"):
        YNetMod.from_official_checkpoint(state, config=tiny_model("ynet").config)
