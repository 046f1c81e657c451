"""Issue 27, item 8: ``benchmark --shard K/N`` runs a fixed part of the plan beside the other shards on one output
folder, and a plain run afterwards merges them into the table an unsharded run writes. With real processes."""

import contextlib
import os
import subprocess
import sys
from types import SimpleNamespace

import pytest

from peft_motion.cli import main
from peft_motion.errors import OutputDirError
from peft_motion.training.benchmark.lock import LOCK_FILE, OutputDirLock, holding_output_dir, shard_lock_name
from peft_motion.training.benchmark.protocol import plan_runs, results_logs
from peft_motion.training.schema.config import load_experiment_config


def _numbers(table: str) -> list[str]:
    """The table's rows, without the lines that depend on which process ran what (none should)."""
    return [line for line in table.splitlines() if line.startswith("|")]


@pytest.mark.slow
def test_two_shards_as_two_processes_give_the_unsharded_table(tiny_experiment, tmp_path, capsys):
    whole = load_experiment_config(tiny_experiment)
    env = {**os.environ, "PEFT_MOTION_CACHE": str(tmp_path / "cache")}
    sharded = tiny_experiment.with_name("sharded.yaml")
    sharded.write_text(tiny_experiment.read_text().replace(str(whole.output_dir), str(tmp_path / "sharded")))
    command = [sys.executable, "-m", "peft_motion.cli", "benchmark", str(sharded), "--shard"]
    shards = [
        subprocess.Popen([*command, f"{k}/2"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for k in (1, 2)
    ]
    try:
        outputs = [shard.communicate(timeout=600) for shard in shards]
    finally:
        for shard in shards:
            shard.kill()
    assert [shard.returncode for shard in shards] == [0, 0], "\n".join(err[-3000:] for _, err in outputs)
    assert "Shard 1/2: 2 ran" in outputs[0][0] and "Shard 2/2: 2 ran" in outputs[1][0]
    folder = tmp_path / "sharded"
    assert not (folder / "table.md").exists()  # shards write no table
    logs = [log.path.name for log in results_logs(folder)]
    assert logs == ["results.jsonl", "results.shard-1-of-2.jsonl", "results.shard-2-of-2.jsonl"]
    planned = [run.id for run in plan_runs(whole, own_domain=True)]
    for k, log in zip((1, 2), results_logs(folder)[1:]):
        assert sorted(log.load()) == sorted(planned[k - 1 :: 2])
    assert main(["benchmark", str(sharded), "--tabulate-only"]) == 0
    assert "Runs: 0 ran, 4 already done" in capsys.readouterr().out
    assert main(["benchmark", str(tiny_experiment)]) == 0  # the same plan in one process
    assert _numbers((folder / "table.md").read_text()) == _numbers((whole.output_dir / "table.md").read_text())


@holding_output_dir
def _hold(config, shard=None):
    """What a benchmark holds while it runs, without the benchmark."""
    return shard


def _running_shard(folder, shard):
    """The locks a running shard holds (``holding_output_dir``'s)."""
    stack = contextlib.ExitStack()
    stack.enter_context(OutputDirLock(folder, shard_lock_name(shard)))
    stack.enter_context(OutputDirLock(folder, LOCK_FILE, shared=True))
    return stack


def test_a_shard_and_a_whole_run_refuse_each_other(tiny_experiment, capsys):
    folder = load_experiment_config(tiny_experiment).output_dir
    with _running_shard(folder, (1, 2)):
        assert main(["benchmark", str(tiny_experiment)]) == 2
        assert "benchmark shards hold it shared" in capsys.readouterr().err
    with OutputDirLock(folder, LOCK_FILE):
        assert main(["benchmark", str(tiny_experiment), "--shard", "2/2"]) == 2
        assert f"another run holds this output folder (PID {os.getpid()} " in capsys.readouterr().err


def test_shards_run_beside_each_other_but_not_twice(tmp_path):
    """Shards used to check the folder by taking its lock for an instant, exclusively: two shards starting
    together could each see the other's check and one refused (a CI failure). Now they hold it shared."""
    config = SimpleNamespace(output_dir=tmp_path / "out")
    with _running_shard(config.output_dir, (1, 3)):
        assert _hold(config, shard=(2, 3)) == (2, 3)
        with _running_shard(config.output_dir, (3, 3)):
            assert _hold(config, shard=(2, 3)) == (2, 3)
            with pytest.raises(OutputDirError, match="another run holds"):
                _hold(config, shard=(3, 3))
            with pytest.raises(OutputDirError, match="benchmark shards hold it shared"):
                _hold(config)
    assert _hold(config) is None  # all released


@pytest.mark.parametrize("shard", ["0/2", "3/2", "2", "a/b"])
def test_a_bad_shard_is_a_usage_error(tiny_experiment, shard, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["benchmark", str(tiny_experiment), "--shard", shard])
    assert exit_info.value.code == 2 and "expected K/N with 1 <= K <= N" in capsys.readouterr().err
