"""Session-wide test settings shared by every folder of the suite."""

import pytest
import torch


# The suite is many tiny models: one intra-op thread avoids OpenMP oversubscription on the 2-core CI machine
# (measured ~5x faster for the tuner battery) and keeps floating-point reductions in a fixed order.
torch.set_num_threads(1)


TINY_EXPERIMENT = """
name: tiny
output_dir: {out}
show_progress: false
torch_threads: 1
data:
  dataset: synthetic
  root: {world}
  mode: crop
  crop_size: 32
  source: {{labels: [Pedestrian]}}
  target: {{labels: [Biker]}}
  target_val: 6
  target_test: 8
model:
  type: ynet
  preset: sdd_shortterm
  overrides:
    resize_factor: 0.125
    encoder_channels: [4, 4, 8, 8, 8]
    decoder_channels: [8, 8, 8, 4, 4]
pretrain:
  epochs: 1
  learning_rate: 1.0e-3
  max_train_windows: 20
adapt:
  epochs: 2
  batch_size: 4
  lr_schedule: step
  lr_milestones: [1]
  n_target: [4]
  seeds: [1]
  methods:
    full: {{learning_rate: 5.0e-5}}
    mosa: {{learning_rate: 3.0e-3, r: 2}}
evaluation:
  num_samples: 5
  num_rounds: 1
  plot_scenes: 2
"""


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory):
    """A one-video synthetic world (pedestrians and cyclists), generated once per test session."""
    from peft_motion.data.synthetic import WorldConfig, write_world

    root = tmp_path_factory.mktemp("world")
    write_world(root, seed=0, config=WorldConfig(sdd_scenes={"plaza": 1}, sdd_duration=60.0, ind_recordings=()))
    return root


@pytest.fixture
def tiny_experiment(tiny_world, tmp_path):
    """Path of a tiny experiment YAML over ``tiny_world`` writing under ``tmp_path / 'out'``."""
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY_EXPERIMENT.format(out=tmp_path / "out", world=tiny_world))
    return path


@pytest.fixture
def l5_copy(tmp_path):
    """A writable copy of the shared real Level 5 zarr (skips without it)."""
    import os
    import shutil
    from pathlib import Path

    real = Path(os.environ.get("PEFT_MOTION_DATA_ROOT", Path(__file__).resolve().parents[2] / "shared" / "data"))
    source = real / "l5" / "single_scene.zarr"
    if not source.is_dir():
        pytest.skip(f"no Level 5 zarr at {source} (set PEFT_MOTION_DATA_ROOT)")
    shutil.copytree(source, tmp_path / "scene.zarr")
    return tmp_path / "scene.zarr"


@pytest.fixture
def world_copy(tiny_world, tiny_experiment, tmp_path):
    """A writable copy of the tiny synthetic world and an experiment over it: ``(config path, SDD root)``."""
    import shutil

    world = tmp_path / "world"
    shutil.copytree(tiny_world, world)
    config = tmp_path / "copy.yaml"
    config.write_text(tiny_experiment.read_text().replace(str(tiny_world), str(world)))
    return config, world / "sdd"
