"""Y-Net / Y-Net-Mod structure against the authors' code: parameter names, shapes, counts, presets, Auto classes."""

import re
import tempfile

import pytest
import torch
from transformers import AutoConfig, AutoModel
from ynet_testing import PRESETS, make_batch, tiny_model

from peft_motion import YNet, YNetConfig, YNetMod, YNetModConfig
from peft_motion.models.ynet import YNET_PRESETS


def _shapes(model):
    return {name: tuple(p.shape) for name, p in model.named_parameters()}


def _conv(out_c, in_c, k=3):
    return {"weight": (out_c, in_c, k, k), "bias": (out_c,)}


def _reference_shapes(prefix, convs):
    return {f"{prefix}.{name}.{p}": shape for name, conv in convs.items() for p, shape in _conv(*conv).items()}


def _decoder_reference(prefix, center_in, block_in, pred_len):
    convs = {"center.0": (2 * center_in, center_in), "center.2": (2 * center_in, 2 * center_in)}
    upsample = [(center_in, 2 * center_in), (32, 64), (32, 64), (32, 64), (16, 32)]  # (out, in)
    convs.update({f"upsample_conv.{i}": shape for i, shape in enumerate(upsample)})
    for i, (c_in, c_out) in enumerate(zip(block_in, [64, 64, 64, 32, 32])):
        convs[f"decoder.{i}.0"] = (c_out, c_in)
        convs[f"decoder.{i}.2"] = (c_out, c_out)
    shapes = _reference_shapes(prefix, convs)
    shapes.update(_reference_shapes(prefix, {"predictor": (pred_len, 32, 1)}))
    return shapes


ENCODER_REFERENCE = {
    "stages.0.0": (32, 14),
    "stages.1.1": (32, 32),
    "stages.1.3": (32, 32),
    "stages.2.1": (64, 32),
    "stages.2.3": (64, 64),
    "stages.3.1": (64, 64),
    "stages.3.3": (64, 64),
    "stages.4.1": (64, 64),
    "stages.4.3": (64, 64),
}


def test_short_term_ynet_parameter_names_and_shapes_match_reference():
    reference = _reference_shapes("encoder", ENCODER_REFERENCE)
    # reference-implementation.md 1.4: goal decoder blocks take [128, 96, 96, 64, 48]; trajectory +1 waypoint
    reference.update(_decoder_reference("goal_decoder", 64, [128, 96, 96, 64, 48], 12))
    reference.update(_decoder_reference("traj_decoder", 65, [130, 97, 97, 65, 49], 12))
    assert _shapes(YNet(YNetConfig())) == reference


def test_long_term_trajectory_decoder_takes_two_waypoint_channels():
    shapes = _shapes(YNet(YNetConfig.from_preset("sdd_longterm")))
    assert shapes["encoder.stages.0.0.weight"] == (32, 11, 3, 3)
    assert shapes["traj_decoder.center.0.weight"] == (132, 66, 3, 3)
    assert [shapes[f"traj_decoder.decoder.{i}.0.weight"][1] for i in range(5)] == [132, 98, 98, 66, 50]
    assert shapes["goal_decoder.predictor.weight"] == (30, 32, 1, 1)


@pytest.mark.parametrize(
    "preset, total, parts",
    [
        ("sdd_shortterm", 1_641_381, (225_696, 701_756, 713_929)),
        ("sdd_longterm", 1_654_022, (224_832, 702_350, 726_840)),
    ],
)
def test_ynet_parameter_counts_match_reference(preset, total, parts):
    model = YNet(YNetConfig.from_preset(preset))
    assert model.num_parameters() == total
    counts = tuple(
        sum(p.numel() for n, p in model.named_parameters() if n.startswith(part + "."))
        for part in ("encoder", "goal_decoder", "traj_decoder")
    )
    assert counts == parts


def test_ynet_mod_branches_have_reference_names_and_counts():
    model = YNetMod(YNetModConfig())
    shapes = _shapes(model)
    counts = {
        branch: sum(p.numel() for n, p in model.named_parameters() if n.startswith(f"encoder.{branch}_stages."))
        for branch in ("scene", "motion", "fusion")
    }
    assert counts == {"scene": 19_408, "motion": 19_696, "fusion": 147_712}
    encoder_convs = sorted({n.rsplit(".", 1)[0] for n in shapes if n.startswith("encoder.")})
    assert encoder_convs == sorted(
        [f"encoder.{b}_stages.0.0" for b in ("scene", "motion")]
        + [f"encoder.{b}_stages.{s}.{j}" for b in ("scene", "motion") for s in (1, 2) for j in (1, 3)]
        + [f"encoder.fusion_stages.{s}.{j}" for s in (0, 1) for j in (1, 3)]
    )
    assert shapes["encoder.scene_stages.0.0.weight"] == (16, 6, 3, 3)
    assert shapes["encoder.motion_stages.0.0.weight"] == (16, 8, 3, 3)
    assert shapes["encoder.scene_stages.2.1.weight"] == (32, 16, 3, 3)
    assert shapes["encoder.fusion_stages.0.1.weight"] == (64, 64, 3, 3)
    assert {n: s for n, s in shapes.items() if "decoder" in n} == {
        n: s for n, s in _shapes(YNet(YNetConfig())).items() if "decoder" in n
    }


def test_parameter_names_never_collide_with_adapter_prefixes(kind):
    names = [n for n, _ in tiny_model(kind).named_parameters()]
    assert not [n for n in names if re.search("mosa_|parallel|lora", n)]


def test_encoder_returns_six_maps_with_the_same_shapes_for_both_architectures():
    shapes = {}
    for kind in ("ynet", "ynet_mod"):
        model = tiny_model(kind)
        batch = make_batch(model, height=64, width=96)
        features = (
            model.encoder(batch["scene"], batch["observed_maps"])
            if kind == "ynet_mod"
            else model.encoder(torch.cat([batch["scene"], batch["observed_maps"]], 1))
        )
        shapes[kind] = [tuple(f.shape) for f in features]
        goal = model.goal_decoder(features)
        assert goal.shape == (2, 12, 64, 96)
    assert shapes["ynet"] == shapes["ynet_mod"]
    assert [s[-2:] for s in shapes["ynet"]] == [(64 // 2**i, 96 // 2**i) for i in (0, 1, 2, 3, 4, 5)]


def test_default_config_is_the_sdd_short_term_preset():
    assert YNetConfig().to_dict() == YNetConfig.from_preset("sdd_shortterm").to_dict()
    assert YNetModConfig().to_dict() == YNetModConfig.from_preset("sdd_shortterm").to_dict()


@pytest.mark.parametrize(
    "preset, resize, obs, pred, waypoints, temperature, threshold",
    [
        ("sdd_shortterm", 0.25, 8, 12, [11], 1.0, 0.01),
        ("sdd_longterm", 0.25, 5, 30, [14, 29], 1.8, 0.002),
        ("ind_shortterm", 0.33, 8, 12, [11], 1.0, 0.002),
        ("ind_longterm", 0.33, 5, 30, [14, 29], 1.8, 0.002),
    ],
)
def test_presets_carry_the_authors_yaml_values(preset, resize, obs, pred, waypoints, temperature, threshold):
    for config_cls in (YNetConfig, YNetModConfig):
        cfg = config_cls.from_preset(preset)
        got = (cfg.resize_factor, cfg.obs_len, cfg.pred_len, cfg.waypoints, cfg.temperature, cfg.rel_threshold)
        assert got == (resize, obs, pred, waypoints, temperature, threshold)
        assert (cfg.num_goals, cfg.use_ttst, cfg.use_cws, cfg.loss_scale, cfg.kernel_length) == (
            20,
            False,
            False,
            1000,
            31,
        )
        assert cfg.heatmap_template_size == int(4200 * resize)
    assert YNetModConfig.from_preset(preset).n_fusion == 2


def test_unknown_preset_error_lists_the_valid_ones():
    with pytest.raises(ValueError, match="unknown preset 'eth'.*ind_longterm.*sdd_shortterm"):
        YNetConfig.from_preset("eth")


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"waypoints": [12]}, r"waypoints \[12\] must lie in \[0, pred_len=12\)"),
        ({"waypoints": [11, 3]}, "increasing"),
        ({"encoder_channels": [32, 32, 64]}, "5 entries"),
    ],
)
def test_invalid_config_fields_are_rejected(overrides, message):
    with pytest.raises(ValueError, match=message):
        YNetConfig(**overrides)


def test_ynet_mod_config_rejects_odd_channels():
    with pytest.raises(ValueError, match="even"):
        YNetModConfig(encoder_channels=[32, 33, 64, 64, 64])


def test_ynet_mod_refuses_a_plain_ynet_config():
    with pytest.raises(TypeError, match="YNetModConfig"):
        YNetMod(YNetConfig())


@pytest.mark.parametrize("preset", PRESETS)
def test_auto_classes_build_every_preset(preset, kind):
    model_cls, config_cls = {"ynet": (YNet, YNetConfig), "ynet_mod": (YNetMod, YNetModConfig)}[kind]
    config = AutoConfig.for_model(kind, **YNET_PRESETS[preset])
    assert type(config) is config_cls
    model = AutoModel.from_config(config)
    assert type(model) is model_cls
    assert model.config.waypoints == config_cls.from_preset(preset).waypoints


def _versionless(config):
    return {k: v for k, v in config.to_dict().items() if k not in ("transformers_version", "_name_or_path")}


def test_save_pretrained_round_trip_is_exact(kind):
    model = tiny_model(kind, "ind_longterm", seed=3)
    batch = make_batch(model)
    with tempfile.TemporaryDirectory() as folder:
        model.save_pretrained(folder)
        loaded = AutoModel.from_pretrained(folder)
    assert type(loaded) is type(model)
    assert _versionless(loaded.config) == _versionless(model.config)
    assert loaded.config.waypoints == [14, 29] and loaded.config.resize_factor == 0.33
    reference, state = model.state_dict(), loaded.state_dict()
    assert reference.keys() == state.keys()
    assert all(torch.equal(reference[k], state[k]) for k in reference)
    out_a = model(batch["scene"], batch["observed_maps"], batch["future"])
    out_b = loaded.eval()(batch["scene"], batch["observed_maps"], batch["future"])
    assert torch.equal(out_a.goal_logits, out_b.goal_logits) and torch.equal(out_a.loss, out_b.loss)


def test_fresh_weights_use_torch_default_scale_not_normal_0_02():
    conv = YNet(YNetConfig()).encoder.stages[2][1]  # 32 -> 64: kaiming-uniform bound 1/sqrt(288)
    bound = 1 / (32 * 9) ** 0.5
    assert conv.weight.abs().max() <= bound + 1e-6
    assert conv.weight.std() > 0.5 * bound / 3**0.5
