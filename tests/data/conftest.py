"""Shared fixtures of the data tests: the real-data root, tiny SDD-format worlds and a slow reference reader."""

from __future__ import annotations

import os
import zlib
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest


REPO_ROOT = Path(__file__).resolve().parents[2]


def shared_data_root() -> Path:
    """`$PEFT_MOTION_DATA_ROOT`, else `../shared/data` beside the repository."""
    return Path(os.environ.get("PEFT_MOTION_DATA_ROOT", REPO_ROOT.parent / "shared" / "data"))


@pytest.fixture
def data_root() -> Path:
    """The configured real-data root (may be absent: tests skip themselves)."""
    return shared_data_root()


@pytest.fixture
def real_sdd_root() -> Path:
    root = shared_data_root() / "sdd"
    if not (root / "annotations").is_dir():
        pytest.skip(f"real SDD data not found at {root} (set PEFT_MOTION_DATA_ROOT)")
    return root


def sdd_line(track, box, frame, lost=0, occluded=0, generated=0, label="Pedestrian") -> str:
    xmin, ymin, xmax, ymax = box
    return f'{track} {xmin} {ymin} {xmax} {ymax} {frame} {lost} {occluded} {generated} "{label}"\n'


def random_sdd_lines(rng: np.random.Generator, num_tracks: int, width: int, height: int) -> list[str]:
    """Tracks in the real SDD layout: consecutive frames per track, lost runs, mixed labels and lengths."""
    labels = ["Pedestrian", "Biker", "Skater", "Cart", "Car", "Bus"]
    lines = []
    for track in range(num_tracks):
        length = int(rng.integers(50, 1300))
        start = int(rng.integers(0, 300))
        label = labels[int(rng.integers(len(labels)))]
        centre = rng.uniform([40, 40], [width - 40, height - 40]) + np.cumsum(rng.normal(0, 1.5, (length, 2)), axis=0)
        centre = np.clip(centre, 10, [width - 10, height - 10])
        lost = np.zeros(length, dtype=int)
        for _ in range(int(rng.integers(0, 3))):  # lost runs split the track into fragments
            a = int(rng.integers(0, length))
            lost[a : a + int(rng.integers(1, 60))] = 1
        half = rng.integers(5, 15, size=2)
        for t in range(length):
            x, y = int(centre[t, 0]), int(centre[t, 1])
            box = (x - half[0], y - half[1], x + half[0] + int(t % 2), y + half[1])
            lines.append(sdd_line(track, box, start + t, lost[t], int(rng.integers(2)), int(rng.integers(2)), label))
    return lines


def write_sdd_video(root: Path, scene_id: str, lines: list[str], size=(300, 420), mask_classes=(1, 2, 3, 4, 5)):
    """Write `annotations/<scene>/video<N>/{annotations.txt, reference.jpg}` and `masks/<scene_id>_mask.png`."""
    scene, _, video = scene_id.rpartition("_")
    folder = root / "annotations" / scene / f"video{video}"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "annotations.txt").write_text("".join(lines))
    height, width = size
    rng = np.random.default_rng(zlib.crc32(scene_id.encode()))
    cv2.imwrite(str(folder / "reference.jpg"), rng.integers(0, 255, (height, width, 3), dtype=np.uint8))
    if mask_classes:
        mask = np.zeros((height, width), dtype=np.uint8)
        bands = np.array_split(np.arange(width), len(mask_classes))
        for value, cols in zip(mask_classes, bands):
            mask[:, cols] = value
        (root / "masks").mkdir(exist_ok=True)
        cv2.imwrite(str(root / "masks" / f"{scene_id}_mask.png"), mask)
    return folder / "annotations.txt"


@pytest.fixture
def sdd_world(tmp_path) -> Path:
    """A tiny SDD root: three videos of two scenes, random tracks, reference images and masks."""
    rng = np.random.default_rng(0)
    root = tmp_path / "sdd"
    for scene_id, tracks in (("alpha_0", 25), ("alpha_3", 15), ("beta_1", 20)):
        write_sdd_video(root, scene_id, random_sdd_lines(rng, tracks, 420, 300))
    return root


def reference_windows(path: Path, step: int, window: int, stride: int, keep_first_row: bool = True) -> list[dict]:
    """Slow, independent SDD windowing: plain loops over the rows of one file (test oracle)."""
    lines = [line for line in Path(path).read_text().splitlines() if line.strip()]
    if not keep_first_row:
        lines = lines[1:]
    tracks: dict[int, list] = {}
    for line in lines:
        tok = line.split()
        if int(tok[6]) == 1:
            continue
        x = (float(tok[1]) + float(tok[3])) / 2
        y = (float(tok[2]) + float(tok[4])) / 2
        tracks.setdefault(int(tok[0]), []).append((int(tok[5]), x, y, tok[9].strip('"')))
    windows = []
    for track_id in sorted(tracks):
        rows = sorted(tracks[track_id])
        fragments, current = [], []
        for row in rows:
            if current and (row[0] - current[-1][0] != 1 or row[3] != current[-1][3]):
                fragments.append(current)
                current = []
            current.append(row)
        fragments.append(current)
        for fragment in fragments:
            kept = fragment[::step]
            start = 0
            while start + window <= len(kept):
                chunk = kept[start : start + window]
                windows.append(
                    {
                        "track_id": track_id,
                        "label": chunk[0][3],
                        "frames": [r[0] for r in chunk],
                        "xy": [(r[1], r[2]) for r in chunk],
                    }
                )
                start += stride
    return windows


@pytest.fixture
def sdd_tools() -> SimpleNamespace:
    """The SDD fixture writers and the slow reference reader, for tests in any file of this folder."""
    return SimpleNamespace(
        line=sdd_line, random_lines=random_sdd_lines, write_video=write_sdd_video, reference_windows=reference_windows
    )
