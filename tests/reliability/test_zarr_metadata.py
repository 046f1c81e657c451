"""Issue 27, item 3: a Level 5 zarr's metadata is checked against its chunk files and its arrays against each other;
every metadata error names the file."""

import json

import numpy as np
import pytest
import zarr

from peft_motion.data.l5 import open_zarr
from peft_motion.errors import DataError


def _edit_zarray(folder, **changes):
    meta = folder / ".zarray"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), **changes}))


def test_the_real_zarr_opens_with_every_check(l5_copy):
    data = open_zarr(l5_copy)
    assert (len(data.scenes), len(data.frames), len(data.agents)) == (1, 248, 20802)


@pytest.mark.parametrize(
    "array, rows, pattern",
    [
        ("frames", 744, r"frames/\.zarray: shape claims 744 rows but the last scenes\.frame_index_interval ends at"),
        ("agents", 30000, r"agents/\.zarray: shape claims 30000 rows.*frames\.agent_index_interval"),
    ],
)
def test_a_shape_claiming_more_rows_than_written_is_refused(l5_copy, array, rows, pattern):
    _edit_zarray(l5_copy / array, shape=[rows])
    with pytest.raises(DataError, match=pattern):
        open_zarr(l5_copy)


def test_padded_frames_claimed_by_a_scene_are_refused_by_their_timestamps(l5_copy):
    _edit_zarray(l5_copy / "frames", shape=[744])
    scenes = zarr.open_array(str(l5_copy / "scenes"), mode="r+")
    rows = scenes[:]
    rows["frame_index_interval"][0, 1] = 744
    scenes[:] = rows
    with pytest.raises(DataError, match=r"frames: timestamps must increase within a scene, but frame 248 \(scene 0\)"):
        open_zarr(l5_copy)


def test_a_shape_cut_short_is_refused_by_the_chunk_files_and_the_intervals(l5_copy):
    _edit_zarray(l5_copy / "agents", shape=[15000])
    with pytest.raises(DataError, match=r"agents/\.zarray: shape \[15000\].*chunk file\(s\) \['1'\] lie past it"):
        open_zarr(l5_copy)
    _edit_zarray(l5_copy / "agents", shape=[20000])
    (l5_copy / "agents" / "1").unlink()
    with pytest.raises(DataError, match=r"frames: agent_index_interval of row \d+ is .*not inside the 20000 rows"):
        open_zarr(l5_copy)


@pytest.mark.parametrize("array", ["frames", "agents"])
def test_a_truncated_zarray_names_its_file(l5_copy, array):
    meta = l5_copy / array / ".zarray"
    meta.write_text(meta.read_text()[:200])
    with pytest.raises(DataError, match=rf"{meta}: not valid zarr metadata JSON"):
        open_zarr(l5_copy)


def test_a_non_integer_shape_names_its_file(l5_copy):
    _edit_zarray(l5_copy / "scenes", shape=["1"])
    with pytest.raises(DataError, match=r"scenes/\.zarray: 'shape' must be a one-element list of an integer"):
        open_zarr(l5_copy)


def test_overlapping_intervals_are_refused(l5_copy):
    frames = zarr.open_array(str(l5_copy / "frames"), mode="r+")
    rows = frames[:]
    rows["agent_index_interval"][5, 0] -= 1
    frames[:] = rows
    with pytest.raises(DataError, match=r"frames: agent_index_interval of row 5 starts at .* before row 4 ends"):
        open_zarr(l5_copy)
    assert np.all(np.diff(zarr.open_array(str(l5_copy / "frames"))["timestamp"]) > 0)
