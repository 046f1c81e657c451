"""inD reader: scale, scene mapping and windows on generated recordings (beside a copy of the real recording-00
metadata when it is there), the vehicle speed filter, and errors that name the file and line."""

from __future__ import annotations

import csv
import shutil

import cv2
import numpy as np
import pytest

from peft_motion.data import ind


TRACK_HEADER = (
    "recordingId,trackId,frame,trackLifetime,xCenter,yCenter,heading,width,length,xVelocity,yVelocity,"
    "xAcceleration,yAcceleration,lonVelocity,latVelocity,lonAcceleration,latAcceleration"
)
META_HEADER = "recordingId,trackId,initialFrame,finalFrame,numFrames,width,length,class"
RECORDING_HEADER = (
    "recordingId,locationId,frameRate,speedLimit,weekday,startTime,duration,numTracks,numVehicles,numVRUs,"
    "latLocation,lonLocation,xUtmOrigin,yUtmOrigin,orthoPxToMeter"
)


def track_lines(recording: int, track: int, frames, xy_m) -> list[str]:
    """Rows in the exact 17-column layout (metres, y up; the unused columns are plausible constants)."""
    return [
        f"{recording},{track},{f},{f - frames[0]},{x:.5f},{y:.5f},90.00000,0.00000,0.00000,0.10000,0.20000,"
        "0.00000,0.00000,0.22361,0.00000,0.00000,0.00000"
        for f, (x, y) in zip(frames, xy_m)
    ]


def write_recording(folder, recording: int, location_id: int, ortho: float, tracks: dict, extra_lines=()):
    """``tracks``: trackId → (class, frames, xy in background pixels). Writes all four files of one recording."""
    folder.mkdir(parents=True, exist_ok=True)
    lines, meta = [], []
    for track, (cls, frames, xy_px) in sorted(tracks.items()):
        xy_m = np.asarray(xy_px, dtype=np.float64) * ortho * 12 * np.array([1.0, -1.0])
        lines += track_lines(recording, track, list(frames), xy_m)
        meta.append(f"{recording},{track},{frames[0]},{frames[-1]},{len(frames)},0.00000,0.00000,{cls}")
    (folder / f"{recording:02d}_tracks.csv").write_text("\n".join([TRACK_HEADER, *lines, *extra_lines]) + "\n")
    (folder / f"{recording:02d}_tracksMeta.csv").write_text("\n".join([META_HEADER, *meta]) + "\n")
    (folder / f"{recording:02d}_recordingMeta.csv").write_text(
        f"{RECORDING_HEADER}\n{recording},{location_id},25.00000,13.88889,monday,8,100.0,{len(tracks)},0,"
        f"{len(tracks)},0.0,0.0,0.0,0.0,{ortho!r}\n"
    )
    cv2.imwrite(str(folder / f"{recording:02d}_background.png"), np.zeros((60, 80, 3), np.uint8))
    return folder


def straight_track(cls, start, length, origin, velocity):
    frames = np.arange(start, start + length)
    return cls, frames, np.asarray(origin) + np.outer(np.arange(length), velocity)


def expected_windows(tracks: dict, step: int, window: int, stride: int, recording: int):
    """Slow, independent windowing of continuous tracks: (track id, label, frames, xy) per window."""
    out = []
    for track, (cls, frames, xy) in sorted(tracks.items()):
        kept = list(range(0, len(frames), step))
        start = 0
        while start + window <= len(kept):
            rows = kept[start : start + window]
            out.append((recording * ind.TRACK_ID_STRIDE + track, cls, np.asarray(frames)[rows], np.asarray(xy)[rows]))
            start += stride
    return out


def assert_windows_equal(windows, expected):
    assert len(windows) == len(expected)
    for i, (track_id, cls, frames, xy) in enumerate(expected):
        assert windows.track_id[i] == track_id and windows.label[i] == cls
        np.testing.assert_array_equal(windows.frames[i], frames)
        np.testing.assert_allclose(windows.xy[i], xy, atol=2e-3)  # 5 decimals of metres ≈ 1e-3 px


def test_scale_and_windows_on_a_generated_recording(tmp_path):
    tracks = {
        3: straight_track("pedestrian", 0, 450, (100.0, 50.0), (0.3, 0.1)),
        7: straight_track("car", 40, 300, (10.0, 400.0), (2.0, -0.5)),
        9: straight_track("bicycle", 5, 199, (500.0, 200.0), (1.0, 1.0)),  # one frame short of a window
    }
    write_recording(tmp_path, 8, 1, 0.00814636091724916, tracks)
    windows = ind.load_windows(tmp_path, cache_dir=None)
    assert set(windows.scene_id) == {"scene2"}
    assert_windows_equal(windows, expected_windows(tracks, 10, 20, 20, 8))
    assert windows.step == 10 and windows.obs_len == 8
    np.testing.assert_allclose(windows.avg_speed[windows.label == "car"], np.hypot(2.0, 0.5), rtol=1e-4)


def test_long_term_windows_use_every_25th_frame(tmp_path):
    tracks = {1: straight_track("pedestrian", 0, 2000, (100.0, 50.0), (0.1, 0.05))}
    write_recording(tmp_path, 18, 2, 0.00814636091724502, tracks)
    windows = ind.load_windows(tmp_path, cache_dir=None, **{k: ind.LONG_TERM[k] for k in ("step", "window", "stride")})
    assert set(windows.scene_id) == {"scene3"} and windows.obs_len == 5
    assert_windows_equal(windows, expected_windows(tracks, 25, 35, 35, 18))


@pytest.mark.parametrize(
    ("recording", "location_id", "scene"),
    [
        (0, 4, "scene1"),
        (6, 4, "scene1"),
        (7, 1, "scene2"),
        (17, 1, "scene2"),
        (18, 2, "scene3"),
        (29, 2, "scene3"),
        (30, 3, "scene4"),
        (32, 3, "scene4"),
    ],
)
def test_recordings_map_to_the_authors_scene_names(tmp_path, recording, location_id, scene):
    write_recording(tmp_path, recording, location_id, 0.01, {1: straight_track("pedestrian", 0, 200, (5, 5), (1, 0))})
    assert set(ind.load_windows(tmp_path, cache_dir=None).scene_id) == {scene}


def test_rows_outside_the_image_are_dropped_and_split_the_track(tmp_path):
    cls, frames, xy = straight_track("pedestrian", 0, 600, (50.0, 50.0), (0.1, 0.0))
    xy[250:260, 1] = -3.0  # ten rows above the image (y < 0 after negation)
    write_recording(tmp_path, 1, 4, 0.0126999352667008, {4: (cls, frames, xy)})
    split = ind.load_windows(tmp_path, cache_dir=None)
    assert (split.xy >= 0).all()
    pieces = {4: (cls, frames[:250], xy[:250]), 5: (cls, frames[260:], xy[260:])}
    expected = [(1 * ind.TRACK_ID_STRIDE + 4, *rest) for _, *rest in expected_windows(pieces, 10, 20, 20, 1)]
    assert_windows_equal(split, expected)
    unsplit = ind.load_windows(tmp_path, cache_dir=None, split_gaps=False)  # the authors: one track across the gap
    assert len(unsplit) == 2 and (np.diff(unsplit.frames[1]) != 10).any()


def test_min_avg_speed_drops_parked_vehicles(tmp_path):
    tracks = {
        1: straight_track("car", 0, 400, (100.0, 100.0), (0.0, 0.0)),
        2: straight_track("car", 0, 400, (100.0, 200.0), (0.5, 0.0)),
        3: straight_track("truck_bus", 0, 400, (100.0, 300.0), (0.1, 0.0)),
    }
    write_recording(tmp_path, 2, 4, 0.0126999352667008, tracks)
    windows = ind.load_windows(
        tmp_path, classes=["car", "truck_bus"], min_avg_speed=ind.VEHICLE_MIN_AVG_SPEED, cache_dir=None
    )
    assert set(ind.split_track_id(windows.track_id)[1]) == {2}


def test_cache_returns_identical_windows(tmp_path):
    write_recording(tmp_path / "data", 3, 4, 0.0127, {1: straight_track("bicycle", 0, 900, (5, 5), (1, 0.5))})
    cold = ind.load_windows(tmp_path, cache_dir=tmp_path / "cache")
    warm = ind.load_windows(tmp_path, cache_dir=tmp_path / "cache")
    assert cold == warm and len(list((tmp_path / "cache" / "ind").glob("*.npz"))) == 1


@pytest.mark.parametrize(
    ("bad_line", "message"),
    [
        ("5,1,0,0,abc,-1.0,0,0,0,0,0,0,0,0,0,0,0", r"05_tracks\.csv, line 202, column xCenter: expected a number"),
        ("5,1,0,0,1.0,-1.0,0,0", r"05_tracks\.csv, line 202: expected 17 comma-separated columns, got 8"),
        ("5,1,0,0,nan,-1.0,0,0,0,0,0,0,0,0,0,0,0", r"05_tracks\.csv, line 202, column xCenter: expected a finite"),
    ],
)
def test_malformed_track_rows_name_file_and_line(tmp_path, bad_line, message):
    write_recording(
        tmp_path, 5, 4, 0.0127, {1: straight_track("pedestrian", 0, 200, (5, 5), (1, 0))}, extra_lines=[bad_line]
    )
    with pytest.raises(ValueError, match=message):
        ind.load_windows(tmp_path, cache_dir=None)


def test_metadata_errors_name_the_file(tmp_path):
    write_recording(tmp_path, 5, 4, 0.0127, {1: straight_track("pedestrian", 0, 200, (5, 5), (1, 0))})
    meta = tmp_path / "05_tracksMeta.csv"
    meta.write_text(meta.read_text().replace("pedestrian", "tram"))
    with pytest.raises(ValueError, match=r"05_tracksMeta\.csv, line 2: unknown class 'tram'"):
        ind.load_windows(tmp_path, cache_dir=None)
    meta.unlink()
    with pytest.raises(FileNotFoundError, match=r"05_tracksMeta\.csv: missing"):
        ind.load_windows(tmp_path, cache_dir=None)
    write_recording(tmp_path, 5, 2, 0.0127, {1: straight_track("pedestrian", 0, 200, (5, 5), (1, 0))})
    with pytest.raises(
        ValueError, match=r"05_recordingMeta\.csv: locationId 2, but recording 05 belongs to location 4"
    ):
        ind.load_windows(tmp_path, cache_dir=None)
    with pytest.raises(FileNotFoundError, match="No inD recordings"):
        ind.load_windows(tmp_path / "empty", cache_dir=None)


def test_unknown_track_id_names_the_row(tmp_path):
    write_recording(
        tmp_path,
        5,
        4,
        0.0127,
        {1: straight_track("pedestrian", 0, 200, (5, 5), (1, 0))},
        extra_lines=track_lines(5, 99, [0], [(1.0, -1.0)]),
    )
    with pytest.raises(ValueError, match=r"05_tracks\.csv, line 202: trackId 99 is not in 05_tracksMeta\.csv"):
        ind.load_windows(tmp_path, cache_dir=None)


@pytest.fixture
def real_recording_00(data_root, tmp_path):
    """A copy in tmp of the real recording-00 metadata and background (the shared data has no tracks.csv)."""
    source = data_root / "ind"
    names = ["00_recordingMeta.csv", "00_tracksMeta.csv", "00_background.png"]
    if not all((source / name).is_file() for name in names):
        pytest.skip(f"real inD recording-00 metadata not found in {source} (set PEFT_MOTION_DATA_ROOT)")
    folder = tmp_path / "inD-dataset-v1.0" / "data"
    folder.mkdir(parents=True)
    for name in names:
        shutil.copy(source / name, folder / name)
    return folder


@pytest.mark.real_data
def test_real_recording_00_metadata_matches_the_authors_scale(real_recording_00):
    with open(real_recording_00 / "00_recordingMeta.csv", newline="") as handle:
        row = next(csv.DictReader(handle))
    ortho = float(row["orthoPxToMeter"])
    scene1 = ind.location_of_recording(0)
    assert int(row["locationId"]) == scene1.location_id == 4 and scene1.scene == "scene1"
    assert ortho == scene1.ortho_px_to_meter
    assert abs(ortho - scene1.authors_ortho_px_to_meter) / ortho < 1e-5


@pytest.mark.real_data
def test_generated_tracks_beside_real_recording_00_metadata(real_recording_00):
    """Tracks for the real tracksMeta ids, frames and classes: windows, classes, pixels and scene are checked."""
    with open(real_recording_00 / "00_tracksMeta.csv", newline="") as handle:
        meta = list(csv.DictReader(handle))[:40]
    with open(real_recording_00 / "00_recordingMeta.csv", newline="") as handle:
        ortho = float(next(csv.DictReader(handle))["orthoPxToMeter"])
    height, width = cv2.imread(str(real_recording_00 / "00_background.png")).shape[:2]
    rng = np.random.default_rng(0)
    tracks, lines = {}, []
    for row in meta:
        frames = np.arange(int(row["initialFrame"]), int(row["finalFrame"]) + 1)
        start, end = rng.uniform([0, 0], [width, height], size=(2, 2))
        xy_px = start + np.linspace(0.0, 1.0, len(frames))[:, None] * (end - start)
        tracks[int(row["trackId"])] = (row["class"], frames, xy_px)
        xy_m = np.stack([xy_px[:, 0] * ortho * 12, -xy_px[:, 1] * ortho * 12], axis=1)
        lines += track_lines(0, int(row["trackId"]), list(frames), xy_m)
    (real_recording_00 / "00_tracks.csv").write_text("\n".join([TRACK_HEADER, *lines]) + "\n")

    root = real_recording_00.parents[1]
    windows = ind.load_windows(root, cache_dir=None)
    assert set(windows.scene_id) == {"scene1"}
    assert_windows_equal(windows, expected_windows(tracks, 10, 20, 20, 0))
    assert set(windows.label) <= set(ind.CLASSES) and len(set(windows.label)) > 1
    authors = ind.load_windows(root, cache_dir=None, scale="authors")
    np.testing.assert_allclose(authors.xy, windows.xy * ortho / 0.0127, rtol=1e-5, atol=1e-3)
    assert ind.scene_backgrounds(root) == {"scene1": real_recording_00 / "00_background.png"}


def test_blank_lines_are_not_rows(tmp_path):
    tracks = {1: straight_track("pedestrian", 0, 400, (5.0, 5.0), (1.0, 0.0))}
    write_recording(tmp_path, 5, 4, 0.0127, tracks, extra_lines=["", ""])
    assert_windows_equal(ind.load_windows(tmp_path, cache_dir=None), expected_windows(tracks, 10, 20, 20, 5))
