"""SDD reader: windows against a slow reference, filters, first-row handling, bad input, cache."""

from __future__ import annotations

import os
import re
import time

import numpy as np
import pytest

from peft_motion.data import cache as cache_module
from peft_motion.data import sdd
from peft_motion.data.sdd import LONG_TERM, SHORT_TERM, load_windows, window_rows


def assert_matches_reference(tools, windows, scene_id, path, step, window, stride, keep_first_row=True):
    expected = tools.reference_windows(path, step, window, stride, keep_first_row)
    mine = windows.select(windows.scene_id == scene_id)
    assert len(mine) == len(expected)
    if not expected:
        return
    np.testing.assert_array_equal(mine.track_id, [w["track_id"] for w in expected])
    np.testing.assert_array_equal(mine.label, [w["label"] for w in expected])
    np.testing.assert_array_equal(mine.frames, [w["frames"] for w in expected])
    np.testing.assert_allclose(mine.xy, np.asarray([w["xy"] for w in expected], dtype=np.float32))


@pytest.mark.parametrize(
    "settings",
    [SHORT_TERM, LONG_TERM, {"step": 5, "window": 7, "stride": 3, "obs_len": 3}],
    ids=["short", "long", "overlapping"],
)
def test_windows_match_slow_reference_on_generated_videos(sdd_tools, sdd_world, settings):
    windows = load_windows(sdd_world, cache_dir=None, **settings)
    assert len(windows) > 0
    for scene_id in ("alpha_0", "alpha_3", "beta_1"):
        scene, _, video = scene_id.rpartition("_")
        path = sdd_world / "annotations" / scene / f"video{video}" / "annotations.txt"
        assert_matches_reference(
            sdd_tools, windows, scene_id, path, settings["step"], settings["window"], settings["stride"]
        )


@pytest.mark.real_data
@pytest.mark.parametrize("scene_id", ["deathCircle_2", "quad_0", "quad_3", "hyang_8", "nexus_5"])
def test_windows_match_slow_reference_on_real_videos(sdd_tools, real_sdd_root, scene_id):
    scene, _, video = scene_id.rpartition("_")
    path = real_sdd_root / "annotations" / scene / f"video{video}" / "annotations.txt"
    for settings in (SHORT_TERM, LONG_TERM):
        if not sdd_tools.reference_windows(path, settings["step"], settings["window"], settings["stride"]):
            with pytest.raises(ValueError, match=f"no {settings['window']}-position windows"):
                load_windows(real_sdd_root, scenes=[scene_id], cache_dir=None, **settings)
            continue
        windows = load_windows(real_sdd_root, scenes=[scene_id], cache_dir=None, **settings)
        assert set(windows.scene_id) == {scene_id}
        assert_matches_reference(
            sdd_tools, windows, scene_id, path, settings["step"], settings["window"], settings["stride"]
        )


@pytest.mark.real_data
def test_authors_first_row_drop_is_reproducible_on_real_video(sdd_tools, real_sdd_root):
    path = real_sdd_root / "annotations" / "quad" / "video0" / "annotations.txt"
    authors = load_windows(real_sdd_root, scenes=["quad_0"], cache_dir=None, keep_first_row=False)
    assert_matches_reference(sdd_tools, authors, "quad_0", path, 12, 20, 20, keep_first_row=False)


def test_first_row_is_kept_unless_reproducing_the_authors(sdd_tools, tmp_path):
    # 229 consecutive frames from frame 0 → 20 positions at step 12 → exactly one window; without row 0, none.
    lines = [sdd_tools.line(0, (10 + t, 10, 20 + t, 20), t) for t in range(229)]
    lines += [sdd_tools.line(1, (50, 50, 60, 60), t, label="Biker") for t in range(300)]
    sdd_tools.write_video(tmp_path, "solo_0", lines)
    kept = load_windows(tmp_path, cache_dir=None)
    dropped = load_windows(tmp_path, cache_dir=None, keep_first_row=False)
    assert kept.counts() == {("solo_0", "Biker"): 1, ("solo_0", "Pedestrian"): 1}
    assert dropped.counts() == {("solo_0", "Biker"): 1}
    np.testing.assert_array_equal(kept.select(kept.label == "Pedestrian").frames[0], np.arange(0, 229, 12))


def test_lost_rows_are_removed_and_tracks_split_at_gaps(sdd_tools, tmp_path):
    lost = np.zeros(700, dtype=int)
    lost[300:310] = 1  # outside the view for 10 frames: two fragments
    lines = [sdd_tools.line(7, (t, 0, t + 2, 4), t, lost=lost[t]) for t in range(700)]
    sdd_tools.write_video(tmp_path, "gap_0", lines)
    windows = load_windows(tmp_path, cache_dir=None, step=12, window=20, stride=20)
    # fragment 1: frames 0..299 (25 positions → 1 window); fragment 2: 310..699 (33 positions → 1 window)
    np.testing.assert_array_equal(windows.frames[:, 0], [0, 310])
    assert np.all(np.diff(windows.frames, axis=1) == 12)
    np.testing.assert_allclose(windows.xy[1, :, 0], np.arange(310, 550, 12) + 1)  # box centre x = t + 1
    np.testing.assert_allclose(windows.xy[:, :, 1], 2.0)


def test_average_speed_is_pixels_per_frame_over_observed_part(sdd_tools, tmp_path):
    # 2 px/frame in x for the observed part, then standing still: avg_speed must ignore the future.
    x = np.where(np.arange(400) < 7 * 12, 2 * np.arange(400), 2 * 7 * 12)
    sdd_tools.write_video(tmp_path, "speed_0", [sdd_tools.line(0, (x[t], 0, x[t] + 2, 2), t) for t in range(400)])
    windows = load_windows(tmp_path, cache_dir=None)
    np.testing.assert_allclose(windows.avg_speed[0], 2.0, rtol=1e-6)
    long_term = load_windows(tmp_path, cache_dir=None, step=5, window=30, stride=30, obs_len=4)
    np.testing.assert_allclose(long_term.avg_speed[0], 2.0, rtol=1e-6)


def test_scene_ids_come_from_the_folder_layout_and_select_by_name(sdd_world):
    windows = load_windows(sdd_world, cache_dir=None)
    assert sorted(set(windows.scene_id)) == ["alpha_0", "alpha_3", "beta_1"]
    alpha = load_windows(sdd_world, scenes=["alpha"], cache_dir=None)
    assert sorted(set(alpha.scene_id)) == ["alpha_0", "alpha_3"]
    assert sdd.scene_id_of("x/annotations/deathCircle/video2/annotations.txt") == "deathCircle_2"


def test_label_filter_keeps_only_those_labels(sdd_world):
    everything = load_windows(sdd_world, cache_dir=None)
    bikers = load_windows(sdd_world, labels=["Biker", "Bus"], cache_dir=None)
    assert set(bikers.label) <= {"Biker", "Bus"}
    assert len(bikers) == int(np.isin(everything.label, ["Biker", "Bus"]).sum())
    assert bikers == everything.select(everything.filter(labels=["Biker", "Bus"]))


def test_windows_are_ordered_by_scene_track_and_time(sdd_world):
    windows = load_windows(sdd_world, cache_dir=None)
    order = np.lexsort((windows.frames[:, 0], windows.track_id, windows.scene_id))
    np.testing.assert_array_equal(order, np.arange(len(windows)))


def test_unknown_label_or_scene_in_the_filter_is_an_error(sdd_world):
    with pytest.raises(ValueError, match="Unknown SDD label.*Cyclist"):
        load_windows(sdd_world, labels=["Cyclist"], cache_dir=None)
    with pytest.raises(ValueError, match="Scene 'gamma' not found.*alpha_0"):
        load_windows(sdd_world, scenes=["gamma"], cache_dir=None)


def test_scene_empty_after_filtering_is_an_error_naming_the_file(sdd_tools, tmp_path):
    sdd_tools.write_video(tmp_path, "peds_0", [sdd_tools.line(0, (0, 0, 2, 2), t) for t in range(300)])
    with pytest.raises(ValueError, match=r"annotations\.txt: no 20-position windows.*peds_0.*Biker"):
        load_windows(tmp_path, scenes=["peds_0"], labels=["Biker"], cache_dir=None)
    with pytest.raises(ValueError, match="No SDD windows"):
        load_windows(tmp_path, labels=["Biker"], cache_dir=None)


@pytest.mark.parametrize(
    ("bad_line", "message"),
    [
        ('0 1 2 3 4 5 0 0 0 "Pedestrian" 9\n', "expected 10 space-separated columns, got 11"),
        ("0 1 2 3 4 5 0 0 0\n", "expected 10 space-separated columns, got 9"),
        ('0 1 two 3 4 5 0 0 0 "Pedestrian"\n', "column 3: expected a number, got 'two'"),
        ('0 1 nan 3 4 5 0 0 0 "Pedestrian"\n', "column 3: expected a finite number, got 'nan'"),
        ('0 1 2 3 4 5 0 0 0 "Unicorn"\n', 'unknown label "Unicorn"'),
    ],
    ids=["too-many-columns", "too-few-columns", "non-numeric", "nan", "unknown-label"],
)
def test_malformed_line_error_names_file_and_line(sdd_tools, tmp_path, bad_line, message):
    lines = [sdd_tools.line(0, (0, 0, 2, 2), t) for t in range(5)]
    lines.insert(3, bad_line)
    path = sdd_tools.write_video(tmp_path, "bad_0", lines)
    with pytest.raises(ValueError, match=re.escape(f"{path}, line 4") + ".*" + re.escape(message)):
        load_windows(tmp_path, cache_dir=None)


def test_missing_annotations_folder_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="annotations/<scene>/video<N>/annotations.txt"):
        load_windows(tmp_path, cache_dir=None)


def test_window_rows_handles_unsorted_input_and_no_rows():
    track = np.array([1, 0, 1, 0, 0, 1])
    frame = np.array([1, 1, 0, 0, 2, 2])
    rows = window_rows(track, frame, step=1, window=3, stride=3)
    np.testing.assert_array_equal(rows, [[3, 1, 4], [2, 0, 5]])
    assert window_rows(track[:0], frame[:0], step=1, window=3, stride=3).shape == (0, 3)


# --- cache -------------------------------------------------------------------------------------


def cache_files(folder):
    return sorted(p.name for p in folder.rglob("*") if p.is_file())


def test_cache_hit_skips_parsing_and_returns_identical_windows(sdd_world, tmp_path, monkeypatch):
    cache_dir = tmp_path / "cache"
    cold = load_windows(sdd_world, cache_dir=cache_dir)
    assert len(cache_files(cache_dir)) == 3  # one entry per video
    monkeypatch.setattr(sdd, "read_annotations", lambda path: pytest.fail(f"re-parsed {path} on a cache hit"))
    warm = load_windows(sdd_world, cache_dir=cache_dir)
    assert warm == cold
    assert load_windows(sdd_world, labels=["Biker"], cache_dir=cache_dir) == cold.select(cold.label == "Biker")


def test_cache_misses_when_the_file_or_the_settings_change(sdd_world, tmp_path):
    cache_dir = tmp_path / "cache"
    load_windows(sdd_world, cache_dir=cache_dir)
    load_windows(sdd_world, cache_dir=cache_dir, **LONG_TERM)
    assert len(cache_files(cache_dir)) == 6
    path = sdd_world / "annotations" / "beta" / "video1" / "annotations.txt"
    rows = path.read_text().splitlines(keepends=True)
    path.write_text("".join(rows[: len(rows) // 2]))
    os.utime(path, ns=(time.time_ns(), time.time_ns() + 10**9))
    fresh = load_windows(sdd_world, cache_dir=cache_dir)
    assert fresh == load_windows(sdd_world, cache_dir=None)
    assert len(cache_files(cache_dir)) == 7


def test_interrupted_cache_write_leaves_no_file(sdd_world, tmp_path, monkeypatch):
    cache_dir = tmp_path / "cache"

    def crash_midway(handle, **arrays):
        handle.write(b"PK\x03\x04 half an archive")
        raise KeyboardInterrupt

    monkeypatch.setattr(cache_module.np, "savez_compressed", crash_midway)
    with pytest.raises(KeyboardInterrupt):
        load_windows(sdd_world, cache_dir=cache_dir)
    assert cache_files(cache_dir) == []  # neither a final entry nor a temporary file


def test_corrupt_cache_entry_is_rebuilt_with_a_warning(sdd_world, tmp_path):
    cache_dir = tmp_path / "cache"
    cold = load_windows(sdd_world, cache_dir=cache_dir)
    entry = next(cache_dir.rglob("alpha_0-*.npz"))
    entry.write_bytes(entry.read_bytes()[:40])
    with pytest.warns(UserWarning, match="unreadable cache file"):
        again = load_windows(sdd_world, cache_dir=cache_dir)
    assert again == cold
    assert load_windows(sdd_world, cache_dir=cache_dir) == cold  # rewritten, readable again


def test_auto_cache_dir_follows_the_environment(sdd_world, tmp_path, monkeypatch):
    monkeypatch.setenv("PEFT_MOTION_CACHE", str(tmp_path / "env-cache"))
    load_windows(sdd_world)
    assert len(cache_files(tmp_path / "env-cache")) == 3
