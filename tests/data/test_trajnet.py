"""TrajNet-format track files: windows, scene ids, the predefined split, bad input, and the real SDD TrajNet split."""

import numpy as np
import pytest
from conftest import shared_data_root

from peft_motion.data import trajnet


def _write(folder, name, rows):
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.txt"
    path.write_text("".join(f"{f} {t} {x} {y}\n" for f, t, x, y in rows))
    return path


def _track(track, start, length=20, step=12, x0=100.0):
    return [(start + i * step, track, x0 + 2.0 * i, 50.0 + i) for i in range(length)]


@pytest.fixture
def tiny_trajnet(tmp_path):
    _write(tmp_path / "train", "gates_0", _track(3, 0) + _track(1, 24, x0=10.0))
    _write(tmp_path / "test", "coupa_1", _track(7, 120) + _track(8, 0, length=41))
    return tmp_path


def test_windows_scene_ids_and_splits(tiny_trajnet):
    windows = trajnet.load_windows(tiny_trajnet)
    assert windows.scene_id.tolist() == ["coupa_1", "coupa_1", "coupa_1", "gates_0", "gates_0"]
    assert windows.track_id.tolist() == [7, 8, 8, 1, 3]  # a 41-row track gives two windows
    assert windows.xy.shape == (5, 20, 2) and windows.obs_len == 8 and windows.step == 12
    assert set(windows.label.tolist()) == {"Pedestrian"}
    np.testing.assert_allclose(windows.xy[3, :, 0], 10.0 + 2.0 * np.arange(20))
    np.testing.assert_allclose(windows.avg_speed[3], np.hypot(2, 1) / 12, rtol=1e-6)
    assert trajnet.split_scenes(tiny_trajnet) == {"train": ["gates_0"], "test": ["coupa_1"]}
    assert len(trajnet.load_windows(tiny_trajnet, split="train")) == 2
    assert len(trajnet.load_windows(tiny_trajnet, scenes=["coupa_1"])) == 3


def test_frame_gap_splits_a_track_and_short_tracks_are_counted(tmp_path):
    rows = _track(1, 0, length=10) + _track(1, 12 * 12, length=20) + _track(2, 0, length=5)
    _write(tmp_path / "train", "little_0", rows)
    with pytest.warns(UserWarning, match=r"skipped 1 tracks shorter than 20 positions .*'little_0': 1"):
        windows = trajnet.load_windows(tmp_path)
    assert windows.frames[:, 0].tolist() == [144]


@pytest.mark.parametrize(
    "line, message",
    [
        ("24 1 3.0\n", r"bad\.txt, line 3: expected 4 columns"),
        ("24 1 3.0 abc\n", r"bad\.txt, line 3, column 4: expected a number, got 'abc'"),
        ("12 1 3.0 4.0\n", r"bad\.txt, line 3: duplicated \(frame 12, track_id 1\), first at line 2"),
        ("24 1 nan 4.0\n", r"bad\.txt, line 3, column 3: expected a finite number"),
        ("24.5 1 3.0 4.0\n", r"bad\.txt, line 3: frame must be an integer"),
        ("25 1 3.0 4.0\n", r"bad\.txt, line 3: frame 25 is off the 12-frame grid"),
    ],
)
def test_bad_lines_name_file_and_line(tmp_path, line, message):
    path = _write(tmp_path / "train", "bad", [(0, 1, 1.0, 2.0), (12, 1, 2.0, 3.0)])
    path.write_text(path.read_text() + line)
    with pytest.raises(ValueError, match=message):
        trajnet.load_windows(tmp_path)


def test_missing_folder_and_unknown_scene_are_explained(tmp_path, tiny_trajnet):
    with pytest.raises(FileNotFoundError, match=r"expected .*/\{train,test\}/<scene>_<N>\.txt"):
        trajnet.load_windows(tmp_path / "nowhere")
    with pytest.raises(ValueError, match=r"Scenes \['hyang_9'\] not found"):
        trajnet.load_windows(tiny_trajnet, scenes=["hyang_9"])


@pytest.mark.real_data
def test_real_sdd_trajnet_split_counts():
    root = shared_data_root() / "sdd_trajnet"
    if not (root / "train").is_dir():
        pytest.skip(f"the SDD TrajNet split is not at {root} (set PEFT_MOTION_DATA_ROOT)")
    train, test = trajnet.load_windows(root, "train"), trajnet.load_windows(root, "test")
    assert (len(train), len(test)) == (8985, 2829)
    assert (len(set(train.scene_id)), len(set(test.scene_id))) == (31, 17)
    rows = sum(len(path.read_text().splitlines()) for path in sorted(root.glob("*/*.txt")))
    assert rows == (8985 + 2829) * 20
    assert sorted(set(test.scene_id)) == trajnet.split_scenes(root)["test"]
    masks = shared_data_root() / "sdd" / "masks"
    if masks.is_dir():
        missing = sorted(
            sid for sid in set(train.scene_id) | set(test.scene_id) if not (masks / f"{sid}_mask.png").is_file()
        )
        assert missing == ["nexus_2"]
    # constant velocity from the last step, one guess: DATASETS.md's 19.74 / 40.05 px
    last, velocity = test.xy[:, 7], test.xy[:, 7] - test.xy[:, 6]
    forecast = last[:, None] + velocity[:, None] * np.arange(1, 13)[None, :, None]
    errors = np.linalg.norm(forecast - test.xy[:, 8:], axis=-1)
    assert errors.mean() == pytest.approx(19.74, abs=0.01) and errors[:, -1].mean() == pytest.approx(40.05, abs=0.01)
