"""Synthetic style-shift world: written in the real SDD and inD formats, loaded by the real readers, styles that
differ measurably, agents inside their valid areas, seeded determinism."""

from __future__ import annotations

import csv
import re
from dataclasses import replace

import cv2
import numpy as np
import pytest

from peft_motion.data import ind, sdd
from peft_motion.data.synthetic import (
    BIKER,
    DEFAULT_STYLES,
    PEDESTRIAN,
    LayoutConfig,
    MotionStyle,
    SemanticClass,
    WorldConfig,
    write_world,
)


SMALL = WorldConfig(
    sdd_scenes={"plaza": 1},
    sdd_layout=LayoutConfig(size=(512, 512), meters_per_pixel=0.1),
    sdd_duration=45.0,
    ind_recordings=("00",),
    ind_duration=30.0,
    warmup=20.0,
)
SDD_LINE = re.compile(r'^(\d+ ){9}"(Pedestrian|Biker|Skater|Cart|Car|Bus)"$')


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    out = tmp_path_factory.mktemp("world")
    return out, write_world(out, seed=0, config=SMALL)


def test_world_loads_through_the_sdd_reader(world):
    _, roots = world
    windows = sdd.load_windows(roots["sdd"], cache_dir=None)
    assert set(windows.scene_id) == {"plaza_0"}
    assert {"Pedestrian", "Biker"} <= set(windows.label)
    assert (np.diff(windows.frames, axis=1) == 12).all() and windows.xy.shape[1:] == (20, 2)
    assert (windows.xy >= 0).all() and (windows.xy < 512).all()


def test_world_loads_through_the_ind_reader(world):
    _, roots = world
    windows = ind.load_windows(roots["ind"], cache_dir=None)
    assert set(windows.scene_id) == {"scene1"}
    assert {"pedestrian", "bicycle"} <= set(windows.label) <= set(ind.CLASSES)
    assert (np.diff(windows.frames, axis=1) == 10).all()
    height, width = cv2.imread(str(ind.scene_backgrounds(roots["ind"])["scene1"])).shape[:2]
    mask = cv2.imread(str(ind.scene_masks(roots["ind"])["scene1"]), cv2.IMREAD_UNCHANGED)
    assert mask.shape == (height, width)
    assert (windows.xy >= 0).all() and (windows.xy[..., 0] < width).all() and (windows.xy[..., 1] < height).all()


def test_cyclists_move_faster_than_pedestrians(world):
    _, roots = world
    sdd_windows = sdd.load_windows(roots["sdd"], cache_dir=None)
    ind_windows = ind.load_windows(roots["ind"], cache_dir=None)
    for windows, ped, bike in ((sdd_windows, "Pedestrian", "Biker"), (ind_windows, "pedestrian", "bicycle")):
        assert windows.avg_speed[windows.label == bike].mean() > 1.8 * windows.avg_speed[windows.label == ped].mean()
    # and the pedestrian speed is the configured one: 1.25 m/s at 0.1 m/px and 30 fps ≈ 0.42 px/frame
    assert 0.25 < sdd_windows.avg_speed[sdd_windows.label == "Pedestrian"].mean() < 0.5


def test_agents_stay_in_their_valid_areas(world):
    _, roots = world
    rows = sdd.read_annotations(roots["sdd"] / "annotations" / "plaza" / "video0" / "annotations.txt")
    mask = cv2.imread(str(roots["sdd"] / "masks" / "plaza_0_mask.png"), cv2.IMREAD_UNCHANGED)
    cols = ((rows[:, 1] + rows[:, 3]) / 2).astype(int)
    lines = ((rows[:, 2] + rows[:, 4]) / 2).astype(int)
    under = mask[lines, cols]
    valid = {style.label: style.valid_classes for style in DEFAULT_STYLES}
    for code, label in enumerate(sdd.LABELS):
        here = rows[:, 9] == code
        if here.any():
            assert np.isin(under[here], valid[label]).all(), label
    tracks = ind.read_tracks(roots["ind"] / "data" / "00_tracks.csv")
    track_ids, classes = ind.read_tracks_meta(roots["ind"] / "data" / "00_tracksMeta.csv")
    ind_mask = cv2.imread(str(ind.scene_masks(roots["ind"])["scene1"]), cv2.IMREAD_UNCHANGED)
    metres_per_pixel = ind.location_of_recording(0).ortho_px_to_meter * ind.BACKGROUND_SCALE_DOWN
    ind_under = ind_mask[
        (-tracks["yCenter"] / metres_per_pixel).astype(int), (tracks["xCenter"] / metres_per_pixel).astype(int)
    ]
    ind_class = dict(zip(track_ids.tolist(), classes.tolist()))
    ind_valid = {style.ind_class: style.valid_classes for style in DEFAULT_STYLES if style.ind_class}
    row_class = np.array([ind_class[t] for t in tracks["trackId"].tolist()])
    for name, classes_ok in ind_valid.items():
        assert np.isin(ind_under[row_class == name], classes_ok).all(), name
    pedestrians = rows[:, 9] == sdd.LABELS.index("Pedestrian")
    bikers = rows[:, 9] == sdd.LABELS.index("Biker")
    assert (under[pedestrians] == SemanticClass.PAVEMENT).mean() > 0.9
    assert (under[bikers] == SemanticClass.ROAD).mean() > 0.5


def test_files_follow_the_real_formats(world):
    out, roots = world
    video = roots["sdd"] / "annotations" / "plaza" / "video0"
    lines = (video / "annotations.txt").read_text().splitlines()
    assert lines and all(SDD_LINE.match(line) for line in lines)
    generated = np.array([int(line.split()[8]) for line in lines])
    assert 0 < generated.mean() < 1  # interpolated rows between simulation steps are marked, as SDD does
    reference = cv2.imread(str(video / "reference.jpg"))
    mask = cv2.imread(str(roots["sdd"] / "masks" / "plaza_0_mask.png"), cv2.IMREAD_UNCHANGED)
    assert reference.shape == (512, 512, 3) and mask.shape == (512, 512) and mask.dtype == np.uint8
    assert set(np.unique(mask)) <= {int(c) for c in SemanticClass}

    data = roots["ind"] / "data"
    with open(data / "00_tracks.csv", newline="") as handle:
        header, *track_rows = list(csv.reader(handle))
    assert ",".join(header) == (
        "recordingId,trackId,frame,trackLifetime,xCenter,yCenter,heading,width,length,xVelocity,yVelocity,"
        "xAcceleration,yAcceleration,lonVelocity,latVelocity,lonAcceleration,latAcceleration"
    )
    assert {len(row) for row in track_rows} == {17}
    meta = ind.read_recording_meta(data / "00_recordingMeta.csv")
    assert (
        meta["locationId"] == "4" and float(meta["orthoPxToMeter"]) == ind.location_of_recording(0).ortho_px_to_meter
    )
    assert float(meta["frameRate"]) == 25.0
    track_ids, classes = ind.read_tracks_meta(data / "00_tracksMeta.csv")
    assert int(meta["numTracks"]) == len(track_ids) and set(classes) <= set(ind.CLASSES)
    assert (out / "world.json").is_file()


def test_same_seed_gives_identical_files_and_another_seed_does_not(tmp_path):
    config = replace(SMALL, sdd_duration=15.0, ind_duration=10.0)
    first = write_world(tmp_path / "a", seed=3, config=config)
    second = write_world(tmp_path / "b", seed=3, config=config)
    other = write_world(tmp_path / "c", seed=4, config=config)
    for relative in ("annotations/plaza/video0/annotations.txt", "masks/plaza_0_mask.png"):
        assert (first["sdd"] / relative).read_bytes() == (second["sdd"] / relative).read_bytes()
    assert (first["ind"] / "data/00_tracks.csv").read_bytes() == (second["ind"] / "data/00_tracks.csv").read_bytes()
    annotations = "annotations/plaza/video0/annotations.txt"
    assert (first["sdd"] / annotations).read_bytes() != (other["sdd"] / annotations).read_bytes()


def test_style_parameters_are_validated():
    with pytest.raises(ValueError, match="network must be"):
        replace(PEDESTRIAN, network="sky")
    with pytest.raises(ValueError, match="speed and radius"):
        MotionStyle("Biker", "bicycle", "road", speed=0.0, speed_std=0.1, valid_classes=(2,), radius=0.5, box=(1, 1))


def test_styles_change_with_their_parameters(tmp_path):
    slow_bikers = tuple(replace(s, speed=1.0, speed_std=0.1) if s.label == BIKER.label else s for s in DEFAULT_STYLES)
    config = replace(SMALL, styles=slow_bikers, ind_recordings=())
    windows = sdd.load_windows(write_world(tmp_path, seed=0, config=config)["sdd"], cache_dir=None)
    assert windows.avg_speed[windows.label == "Biker"].mean() < 0.4  # 1 m/s at 0.1 m/px, 30 fps ≈ 0.33 px/frame


@pytest.mark.slow
def test_default_world_is_demo_sized(tmp_path):
    roots = write_world(tmp_path, seed=0)
    windows = sdd.load_windows(roots["sdd"], cache_dir=None)
    assert (windows.label == "Pedestrian").sum() >= 300
    for scene in np.unique(windows.scene_id):
        assert ((windows.scene_id == scene) & (windows.label == "Biker")).sum() >= 70, scene
    for reference in (roots["sdd"] / "annotations").glob("*/video*/reference.jpg"):
        assert cv2.imread(str(reference)).shape[:2] == (1024, 1024)
    assert len(ind.load_windows(roots["ind"], cache_dir=None)) > 0
