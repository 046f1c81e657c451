"""`peft-motion prepare` and `synth`: parsing, handlers, printed counts, cache written."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from peft_motion.data import commands, ind, synthetic
from peft_motion.data.sdd import load_windows


@pytest.fixture
def parser():
    parser = argparse.ArgumentParser(prog="peft-motion")
    commands.add_data_commands(parser.add_subparsers(dest="command", required=True))
    return parser


def run(parser, argv):
    args = parser.parse_args(argv)
    return args.handler(args)


def test_prepare_sdd_prints_counts_per_scene_and_label_and_writes_the_cache(parser, sdd_world, tmp_path, capsys):
    cache_dir = tmp_path / "cache"
    assert run(parser, ["prepare", "sdd", "--root", str(sdd_world), "--cache-dir", str(cache_dir)]) == 0
    out = capsys.readouterr().out
    windows = load_windows(sdd_world, cache_dir=None)
    lines = {line.split()[0]: line.split()[1:] for line in out.splitlines() if line.strip()}
    labels = lines["scene"][:-1]
    assert labels == sorted(set(windows.label))
    for scene_id in ("alpha_0", "alpha_3", "beta_1"):
        expected = [int(((windows.scene_id == scene_id) & (windows.label == lb)).sum()) for lb in labels]
        assert [int(v) for v in lines[scene_id]] == [*expected, sum(expected)]
    assert int(lines["total"][-1]) == len(windows)
    assert len(list(cache_dir.rglob("*.npz"))) == 3


def test_prepare_sdd_long_term_and_filters(parser, sdd_world, capsys):
    argv = ["prepare", "sdd", "--root", str(sdd_world), "--term", "long", "--scenes", "alpha", "--cache-dir", "none"]
    run(parser, argv)
    out = capsys.readouterr().out
    assert "beta_1" not in out and "of 35 positions (obs 5, step 30); no cache" in out


def test_prepare_ind_passes_classes_and_the_ind_preset(parser, monkeypatch, tmp_path, capsys):
    seen = {}

    def fake_load_windows(root, **kwargs):
        seen.update(kwargs, root=root)
        return load_windows_stub()

    monkeypatch.setattr(ind, "load_windows", fake_load_windows)
    run(parser, ["prepare", "ind", "--root", str(tmp_path), "--labels", "car", "--term", "long"])
    assert seen["classes"] == ["car"] and seen["step"] == ind.LONG_TERM["step"] and seen["root"] == tmp_path
    assert "scene1" in capsys.readouterr().out


def load_windows_stub():
    from peft_motion.data.sdd import Windows

    return Windows(
        scene_id=np.array(["scene1"]),
        label=np.array(["car"]),
        track_id=np.array([3]),
        frames=np.arange(35)[None],
        xy=np.zeros((1, 35, 2), dtype=np.float32),
        avg_speed=np.zeros(1, dtype=np.float32),
        obs_len=5,
        step=25,
    )


def test_synth_calls_write_world_with_the_seed_and_world(parser, monkeypatch, tmp_path, capsys):
    calls = []
    monkeypatch.setattr(
        synthetic, "write_world", lambda out, seed, config: calls.append((out, seed, config)) or {"sdd": out / "sdd"}
    )
    run(parser, ["synth", "--out", str(tmp_path / "w"), "--seed", "7"])
    run(parser, ["synth", "--out", str(tmp_path / "s"), "--world", "shared_street"])
    assert calls == [
        (tmp_path / "w", 7, synthetic.WORLDS["demo"]),
        (tmp_path / "s", 0, synthetic.WORLDS["shared_street"]),
    ]
    assert "peft-motion prepare sdd --root" in capsys.readouterr().out


def test_synth_refuses_an_unknown_world_naming_the_worlds(parser, tmp_path, capsys):
    args = parser.parse_args(["synth", "--out", str(tmp_path / "w"), "--world", "atlantis"])
    assert args.handler(args) == 2
    assert "--world: expected one of ['demo', 'shared_street'], got 'atlantis'" in capsys.readouterr().err
    assert not (tmp_path / "w").exists()


def test_every_data_command_has_a_handler(parser):
    for argv in (
        ["prepare", "sdd", "--root", "x"],
        ["prepare", "ind", "--root", "x"],
        ["prepare", "l5", "--root", "x"],
    ):
        assert callable(parser.parse_args(argv).handler)
    assert callable(parser.parse_args(["synth", "--out", "x"]).handler)
    with pytest.raises(SystemExit):
        parser.parse_args(["prepare", "nuscenes", "--root", "x"])


@pytest.mark.real_data
def test_prepare_l5_prints_the_real_scene_and_route_split(parser, data_root, capsys):
    zarr_path = data_root / "l5" / "single_scene.zarr"
    if not zarr_path.is_dir():
        pytest.skip(f"real Level 5 sample not found at {zarr_path}")
    run(parser, ["prepare", "l5", "--root", str(zarr_path)])
    out = capsys.readouterr().out
    assert "1 scenes, 248 frames" in out and "route split" in out
