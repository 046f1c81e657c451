"""Splits: counts vs fractions, seeded random split, the authors' sequential split, N_target, id files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from peft_motion.data.sdd import load_windows
from peft_motion.data.splits import (
    Split,
    few_shot_split,
    random_split,
    resolve_count,
    select_n_target,
    sequential_split,
    split_info,
)


def test_values_above_one_are_counts_and_up_to_one_are_fractions():
    assert resolve_count(80, 1000, "val") == 80
    assert resolve_count(0.1, 1005, "val") == 100
    assert resolve_count(1, 7, "test") == 7
    with pytest.raises(ValueError, match="whole numbers"):
        resolve_count(2.5, 10, "val")
    with pytest.raises(ValueError, match="val must be >= 0"):
        resolve_count(-1, 10, "val")


def test_random_split_has_the_paper_sizes_and_is_reproducible_by_seed():
    ids = np.arange(1000) * 3  # ids need not be contiguous
    split = random_split(ids, val=80, test=500, seed=1)
    assert (len(split.train), len(split.val), len(split.test)) == (420, 80, 500)
    np.testing.assert_array_equal(np.sort(np.concatenate([split.train, split.val, split.test])), ids)
    assert random_split(ids, val=80, test=500, seed=1) == split
    other = random_split(ids, val=80, test=500, seed=2)
    assert not np.array_equal(other.test, split.test)
    assert split.info == {"method": "random", "seed": 1, "val": 80, "test": 500}


def test_sequential_split_keeps_id_order_with_test_last():
    split = sequential_split(np.arange(5000)[::-1], val=0.1, test=1500)
    np.testing.assert_array_equal(split.test, np.arange(3500, 5000))
    np.testing.assert_array_equal(split.val, np.arange(3000, 3500))
    np.testing.assert_array_equal(split.train, np.arange(3000))


def test_split_larger_than_the_data_is_an_error():
    with pytest.raises(ValueError, match=r"val \(80\) \+ test \(500\) exceed the 300 available ids"):
        random_split(np.arange(300), val=80, test=500, seed=1)


def test_first_n_rule_is_the_same_for_every_seed_and_random_rule_depends_on_it():
    train = np.array([9, 3, 7, 1, 5, 11, 13])
    np.testing.assert_array_equal(select_n_target(train, 3), [1, 3, 5])
    np.testing.assert_array_equal(select_n_target(train, 3, seed=4), [1, 3, 5])
    drawn = [tuple(select_n_target(train, 3, rule="random", seed=s)) for s in range(6)]
    assert drawn[0] == tuple(select_n_target(train, 3, rule="random", seed=0))
    assert len(set(drawn)) > 1 and all(set(d) <= set(train.tolist()) for d in drawn)
    with pytest.raises(ValueError, match="N_target=8 exceeds the 7 training windows"):
        select_n_target(train, 8)
    with pytest.raises(ValueError, match="needs a seed"):
        select_n_target(train, 2, rule="random")


def test_few_shot_split_keeps_val_and_test_and_records_how(sdd_world):
    windows = load_windows(sdd_world, cache_dir=None)
    split = random_split(np.arange(len(windows)), val=0.1, test=0.2, seed=1, **split_info(windows))
    few = few_shot_split(split, 10, rule="random", seed=3)
    assert len(few.train) == 10 and set(few.train) <= set(split.train)
    np.testing.assert_array_equal(few.val, split.val)
    assert few.info["n_target"] == 10 and few.info["num_windows"] == len(windows)
    few.check(windows)
    with pytest.raises(ValueError, match="Split made for"):
        few.check(windows.select(np.arange(5)))


def test_split_file_round_trips_and_is_written_atomically(tmp_path):
    split = few_shot_split(random_split(np.arange(50), val=5, test=10, seed=0, note="toy"), 4)
    path = split.save(tmp_path / "splits" / "toy.json")
    assert Split.load(path) == split
    assert [p.name for p in path.parent.iterdir()] == ["toy.json"]  # no temporary file left behind
    assert json.loads(path.read_text())["train"] == split.train.tolist()


def test_bad_split_files_are_clear_errors(tmp_path):
    (tmp_path / "a.json").write_text("{not json")
    with pytest.raises(ValueError, match="a.json: not a valid split file"):
        Split.load(tmp_path / "a.json")
    (tmp_path / "b.json").write_text(json.dumps({"format_version": 1, "train": [1]}))
    with pytest.raises(ValueError, match=r"b.json: split file lacks \['val', 'test'\]"):
        Split.load(tmp_path / "b.json")
    with pytest.raises(ValueError, match="overlap"):
        Split([1, 2], [2], [3])
