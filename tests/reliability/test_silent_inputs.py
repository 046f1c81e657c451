"""Issue 10, item 6: inputs that make a metric meaningless are counted and warned about, or refused."""

import numpy as np
import pytest
import torch

from peft_motion import YNet, YNetConfig
from peft_motion.data import SceneMap, TrajectoryDataset, Windows


def _windows(final_x):
    xy = np.zeros((len(final_x), 20, 2), dtype=np.float32)
    xy[:, :, 1] = 64.0
    xy[:, :8, 0] = np.linspace(60, 64, 8)
    xy[:, 8:, 0] = np.linspace(np.full(len(final_x), 66.0), final_x, 12, axis=1)
    n = len(final_x)
    return Windows(
        scene_id=np.full(n, "s"),
        label=np.full(n, "Biker"),
        track_id=np.arange(n),
        frames=np.tile(np.arange(20), (n, 1)),
        xy=xy,
        avg_speed=np.ones(n, dtype=np.float32),
        obs_len=8,
    )


def test_goals_outside_the_crop_or_scene_are_counted():
    windows = _windows([70.0, 150.0, 500.0])  # inside a 64 crop around x=64, outside it, outside the 256 scene too
    maps = {"s": SceneMap(torch.zeros(6, 128, 256), 1.0, (128, 256))}
    crop = TrajectoryDataset(windows, maps, crop_size=64)
    assert crop.goals_outside_input().tolist() == [1, 2]
    scene = TrajectoryDataset(windows, maps)
    assert scene.goals_outside_input().tolist() == [2]


def test_predict_refuses_zero_goals():
    torch.manual_seed(0)
    model = YNet(
        YNetConfig.from_preset("sdd_shortterm", encoder_channels=[4, 4, 8, 8, 8], decoder_channels=[8, 8, 8, 4, 4])
    )
    scene = torch.rand(1, 6, 32, 32)
    maps = model.distance_maps(torch.rand(1, 8, 2) * 31, scene)
    with pytest.raises(ValueError, match="num_goals must be an integer >= 1, got 0"):
        model.predict(scene, maps, num_goals=0)
    assert model.predict(scene, maps, num_goals=3).goals.shape == (1, 3, 2)


def test_a_level5_zarr_with_a_deleted_chunk_is_refused(l5_copy):
    from peft_motion.data.l5 import open_zarr

    open_zarr(l5_copy)  # complete: opens
    (l5_copy / "agents" / "1").unlink()
    with pytest.raises(ValueError, match=r"agents: 1 of \d+ chunk files are missing .*agents/1"):
        open_zarr(l5_copy)


def test_a_level5_zarr_with_a_corrupt_chunk_names_the_array_folder(l5_copy):
    from peft_motion.data.l5 import open_zarr

    chunk = l5_copy / "agents" / "1"
    data = bytearray(chunk.read_bytes())
    data[20:60] = b"\xff" * 40
    chunk.write_bytes(bytes(data[: len(data) // 2]))  # garbled and truncated
    zarr = open_zarr(l5_copy)
    assert len(zarr.agents[:100]) == 100  # the intact chunk still reads
    with pytest.raises(ValueError, match=rf"{l5_copy / 'agents'}: cannot read the chunk.*corrupt or truncated"):
        zarr.agents[19990:20010]


def test_a_batch_of_one_with_three_adapter_names_is_refused():
    from peft import get_peft_model

    from peft_motion import MoSAConfig, YNet, YNetConfig

    torch.manual_seed(0)
    base = YNet(
        YNetConfig.from_preset("sdd_shortterm", encoder_channels=[4, 4, 8, 8, 8], decoder_channels=[8, 8, 8, 4, 4])
    )
    model = get_peft_model(base, MoSAConfig(r=1, groups=["encoder"]))
    model.add_adapter("other", MoSAConfig(r=1, groups=["encoder"]))
    model.eval()
    scene = torch.rand(1, 6, 32, 32)
    maps = base.distance_maps(torch.rand(1, 8, 2) * 31, scene)
    with pytest.raises(
        ValueError, match=r"Length of `adapter_names` should be the same as the number of inputs.*3 and 1"
    ):
        model(scene=scene, observed_maps=maps, adapter_names=["default", "other", "__base__"])
    out = model(scene=scene, observed_maps=maps, adapter_names=["other"])
    assert out.goal_logits.shape[0] == 1
    three = maps.expand(3, -1, -1, -1)
    shared_scene = model(scene=scene, observed_maps=three, adapter_names=["default", "other", "__base__"])
    assert shared_scene.goal_logits.shape[0] == 3  # a scene map shared by the batch still works


def _build(config_path):
    from peft_motion.training.benchmark.experiment import model_config
    from peft_motion.training.datasets.windows import build_experiment_data
    from peft_motion.training.schema.config import load_experiment_config

    config = load_experiment_config(config_path)
    return build_experiment_data(config, model_config(config))


def test_a_video_without_reference_image_fails_or_warns_naming_the_skipped_check(world_copy):
    """Issue 27, item 6: the mask-size check needs reference.jpg; without it, an error (or a warning with
    ``missing_scene_maps: skip``) names the video and the check."""
    import warnings

    from peft_motion.training.schema.config import ConfigError

    config, root = world_copy
    (root / "annotations" / "plaza" / "video0" / "reference.jpg").unlink()
    with pytest.raises(
        ConfigError, match=r"no reference image for \['plaza_0'\].*mask has its reference image's size"
    ):
        _build(config)
    config.write_text(config.read_text().replace("mode: crop", "mode: crop\n  missing_scene_maps: skip"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert len(_build(config).target_test) > 0
    assert any("reference image" in str(w.message) and "is skipped" in str(w.message) for w in caught)
