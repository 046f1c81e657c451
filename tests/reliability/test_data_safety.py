"""Issue 10, item 1: generated data never writes into a folder holding anything it did not create."""

import hashlib

import pytest

from peft_motion.cli import main
from peft_motion.data.synthetic import WorldConfig, write_world
from peft_motion.training.datasets.windows import ensure_synthetic_world
from peft_motion.training.schema.config import ConfigError, load_experiment_config


def _checksums(root):
    return {str(p.relative_to(root)): hashlib.md5(p.read_bytes()).hexdigest() for p in root.rglob("*") if p.is_file()}


@pytest.fixture
def real_looking_root(tmp_path):
    root = tmp_path / "R"
    video = root / "sdd" / "annotations" / "gates" / "video2"
    video.mkdir(parents=True)
    (video / "annotations.txt").write_text('0 10 10 20 20 0 0 0 0 "Biker"\n')
    (root / "sdd" / "estimated_scales.yaml").write_text("gates:\n   video2:\n      scale: 0.04\n")
    return root


def test_synth_refuses_a_folder_with_real_data_and_leaves_it_untouched(real_looking_root, capsys):
    before = _checksums(real_looking_root)
    assert main(["synth", "--out", str(real_looking_root)]) == 2
    assert "did not write" in capsys.readouterr().err
    assert _checksums(real_looking_root) == before


def test_a_synthetic_experiment_over_real_data_is_refused_before_any_work(real_looking_root, tmp_path):
    before = _checksums(real_looking_root)
    path = tmp_path / "exp.yaml"
    path.write_text(
        f"name: t\ndata: {{dataset: synthetic, root: {real_looking_root}}}\nmodel: {{type: ynet}}\n"
        "adapt: {methods: {full: {learning_rate: 1.0e-4}}}\n"
    )
    with pytest.raises(ConfigError, match=r"data.root.*did not write"):
        ensure_synthetic_world(load_experiment_config(path))
    assert _checksums(real_looking_root) == before


def test_a_world_can_be_rewritten_in_place_but_not_once_foreign_files_appear(tmp_path):
    small = WorldConfig(sdd_scenes={"plaza": 1}, sdd_duration=20.0, ind_recordings=())
    write_world(tmp_path / "w", seed=0, config=small)
    first = _checksums(tmp_path / "w")
    write_world(tmp_path / "w", seed=0, config=small)  # its own files: allowed, byte-identical
    assert _checksums(tmp_path / "w") == first
    (tmp_path / "w" / "sdd" / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="notes.txt"):
        write_world(tmp_path / "w", seed=0, config=small)


def test_a_mask_of_another_size_than_its_reference_image_is_refused(tmp_path):
    import cv2
    import numpy as np

    from peft_motion.training.benchmark.experiment import model_config
    from peft_motion.training.datasets.windows import build_experiment_data

    small = WorldConfig(sdd_scenes={"plaza": 1}, sdd_duration=60.0, ind_recordings=())
    roots = write_world(tmp_path / "w", seed=0, config=small)
    path = tmp_path / "exp.yaml"
    path.write_text(
        f"name: t\ndata: {{dataset: sdd, root: {roots['sdd']}, source: {{labels: [Pedestrian]}}, "
        "target: {labels: [Biker]}, target_val: 2, target_test: 2}\nmodel: {type: ynet}\n"
        "adapt: {n_target: [1], methods: {full: {learning_rate: 1.0e-4}}}\n"
    )
    config = load_experiment_config(path)
    build_experiment_data(config, model_config(config))  # the world's masks fit
    mask = roots["sdd"] / "masks" / "plaza_0_mask.png"
    cv2.imwrite(str(mask), np.ones((10, 12), dtype=np.uint8))
    with pytest.raises(ConfigError, match=r"plaza_0_mask.png is 12x10 px but its reference image .* does not belong"):
        build_experiment_data(config, model_config(config))
