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
    WORLDS,
    LayoutConfig,
    MotionStyle,
    SemanticClass,
    WorldConfig,
    world_matches,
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


def _share_under(roots, scene: str, label: str, semantic_class: int) -> float:
    rows = sdd.read_annotations(roots["sdd"] / "annotations" / scene / "video0" / "annotations.txt")
    mask = cv2.imread(str(roots["sdd"] / "masks" / f"{scene}_0_mask.png"), cv2.IMREAD_UNCHANGED)
    under = mask[((rows[:, 2] + rows[:, 4]) / 2).astype(int), ((rows[:, 1] + rows[:, 3]) / 2).astype(int)]
    return float((under[rows[:, 9] == sdd.LABELS.index(label)] == semantic_class).mean())


def test_a_scene_network_moves_one_style_in_that_scene_only(tmp_path):
    """``scene_networks``: pedestrians walk in the lanes of the ``street`` scene, on the pavements elsewhere; the
    other scenes' files are those of the world without the street, byte for byte."""
    plain = replace(SMALL, ind_recordings=())
    street = replace(plain, sdd_scenes={"plaza": 1, "street": 1}, scene_networks={"street": {"Pedestrian": "road"}})
    roots = write_world(tmp_path / "street", seed=0, config=street)
    plain_roots = write_world(tmp_path / "plain", seed=0, config=plain)
    # in the lanes (the rest: the zebra crossings, painted as pavement, that the lanes run through)
    assert _share_under(roots, "street", "Pedestrian", SemanticClass.ROAD) > 0.6
    assert _share_under(roots, "plaza", "Pedestrian", SemanticClass.ROAD) < 0.05
    for name in ("annotations/plaza/video0/annotations.txt", "masks/plaza_0_mask.png"):
        assert (roots["sdd"] / name).read_bytes() == (plain_roots["sdd"] / name).read_bytes(), name
    assert street.styles_in("plaza") == street.styles
    walker = dict(zip([s.label for s in street.styles], street.styles_in("street")))["Pedestrian"]
    assert walker.network == "road" and SemanticClass.ROAD in walker.valid_classes


@pytest.mark.parametrize(
    ("networks", "message"),
    [
        ({"nowhere": {"Pedestrian": "road"}}, r"scene 'nowhere' is not one of sdd_scenes \['plaza'\]"),
        ({"plaza": {"Unicorn": "road"}}, r"label 'Unicorn' is not a style; expected one of \['Biker'"),
        ({"plaza": {"Pedestrian": "sky"}}, r"\['plaza'\]\['Pedestrian'\]: expected one of \['pavement', 'road'\]"),
    ],
)
def test_bad_scene_networks_are_refused_naming_what_exists(networks, message):
    with pytest.raises(ValueError, match=message):
        replace(SMALL, scene_networks=networks)


def test_world_matches_its_seed_and_config_and_reads_old_records(tmp_path):
    import json

    write_world(tmp_path, seed=0, config=replace(SMALL, ind_recordings=()))
    assert world_matches(tmp_path, 0, replace(SMALL, ind_recordings=()))
    assert not world_matches(tmp_path, 1, replace(SMALL, ind_recordings=()))
    assert not world_matches(tmp_path, 0, SMALL)
    record = json.loads((tmp_path / "world.json").read_text())
    del record["config"]["scene_networks"]  # a world written before the field existed
    (tmp_path / "world.json").write_text(json.dumps(record))
    assert world_matches(tmp_path, 0, replace(SMALL, ind_recordings=()))


def test_the_shared_street_world_adds_one_scene_to_the_demo_world():
    demo, street = WORLDS["demo"], WORLDS["shared_street"]
    assert {**demo.sdd_scenes, "street": 1} == street.sdd_scenes
    assert replace(street, sdd_scenes=demo.sdd_scenes, scene_networks={}) == demo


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
