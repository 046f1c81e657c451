"""Issue 27, item 5: one error style. The package's own exception types carry the message; the CLI prints it as one
line, ``peft-motion <command>: error: …`` (exit 2), and shows the traceback only with ``--debug`` or
``PEFT_MOTION_DEBUG=1``."""

import json
import os

import cv2
import numpy as np
import pytest
import torch

from peft_motion.cli import main
from peft_motion.errors import DataError, PeftMotionError


def _one_error_line(capsys, command: str, *needles: str) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("peft-motion ") and ": error: " in line]
    assert len(lines) == 1 and lines[0].startswith(f"peft-motion {command}: error: "), err[-2000:]
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0]
    return lines[0]


def _rgb(path):
    mask = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)  # same size: the mask-size check passes
    cv2.imwrite(str(path), np.repeat(mask[..., None], 3, axis=2))


def _uint16(path):
    cv2.imwrite(str(path), cv2.imread(str(path), cv2.IMREAD_UNCHANGED).astype(np.uint16))  # valid ids, 16-bit pixels


def _not_png(path):
    path.write_bytes(b"this is not an image\n")


def _class_out_of_range(path):
    mask = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    mask[0, 0] = 9
    cv2.imwrite(str(path), mask)


@pytest.mark.parametrize(
    "damage, says",
    [
        (_rgb, "one channel of class ids"),
        (_uint16, "8-bit class ids, got uint16"),
        (_not_png, "not a readable image"),
        (_class_out_of_range, "class id 9 found"),
    ],
    ids=["rgb", "uint16", "not_png", "class_out_of_range"],
)
def test_a_bad_mask_is_one_error_line_naming_it(world_copy, capsys, damage, says):
    config, root = world_copy
    mask = root / "masks" / "plaza_0_mask.png"
    damage(mask)
    assert main(["pretrain", str(config)]) == 2
    _one_error_line(capsys, "pretrain", "plaza_0_mask.png", says)


def test_prepare_sdd_data_error_is_one_line_and_debug_shows_the_traceback(world_copy, capsys, monkeypatch):
    _, root = world_copy
    annotations = root / "annotations" / "plaza" / "video0" / "annotations.txt"
    annotations.write_text(annotations.read_text() + "1 2 3\n")
    command = ["prepare", "sdd", "--root", str(root), "--cache-dir", "none"]
    assert main(command) == 2
    _one_error_line(capsys, "prepare sdd", "annotations.txt")
    with pytest.raises(DataError):
        main(["--debug", *command])
    monkeypatch.setenv("PEFT_MOTION_DEBUG", "1")
    with pytest.raises(DataError):
        main(command)


def test_prepare_l5_data_error_is_one_line(l5_copy, capsys):
    meta = l5_copy / "frames" / ".zarray"
    meta.write_text(meta.read_text()[:100])
    assert main(["prepare", "l5", "--root", str(l5_copy)]) == 2
    _one_error_line(capsys, "prepare l5", str(meta))


class _Payload:
    def __reduce__(self):
        return (os.system, (f"touch {os.environ['PWNED_MARK']}",))


@pytest.mark.parametrize("kind", ["model", "adapter"])
def test_a_refused_pickle_under_evaluate_is_one_line_and_runs_nothing(
    tiny_experiment, tmp_path, capsys, kind, monkeypatch
):
    from peft_motion import YNet, prepare_for_adaptation
    from peft_motion.training.benchmark.experiment import model_config
    from peft_motion.training.schema.config import load_experiment_config

    mark = tmp_path / "PWNED"
    monkeypatch.setenv("PWNED_MARK", str(mark))
    base = YNet(model_config(load_experiment_config(tiny_experiment)))
    base.save_pretrained(tmp_path / "base")
    folder = tmp_path / "base"
    if kind == "adapter":
        folder = tmp_path / "adapter"
        prepare_for_adaptation(base, "mosa", r=2, groups=["encoder"])[0].save_pretrained(folder)
        settings = json.loads((folder / "adapter_config.json").read_text())
        settings["base_model_name_or_path"] = str(tmp_path / "base")
        (folder / "adapter_config.json").write_text(json.dumps(settings))
    for weights in folder.glob("*.safetensors"):
        weights.unlink()
    torch.save({"weight": _Payload()}, folder / ("adapter_model.bin" if kind == "adapter" else "pytorch_model.bin"))
    assert main(["evaluate", str(tiny_experiment), "--checkpoint", str(folder)]) == 2
    _one_error_line(capsys, "evaluate", ".bin", "refused")
    assert not mark.exists()


def test_an_output_dir_below_a_regular_file_is_one_line(tiny_experiment, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("user data\n")
    assert main(["pretrain", str(tiny_experiment), "--output-dir", str(blocker / "out")]) == 2
    _one_error_line(capsys, "pretrain", f"{blocker} is a file", "output_dir")
    assert blocker.read_text() == "user data\n"


def test_an_interrupt_is_one_line_with_the_signal_exit_status(tiny_experiment, capsys, monkeypatch):
    from peft_motion.training.benchmark import protocol

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt("signal 15")

    monkeypatch.setattr(protocol, "run_benchmark", interrupted)
    assert main(["benchmark", str(tiny_experiment)]) == 128 + 15
    _one_error_line(capsys, "benchmark", "interrupted by signal 15 (SIGTERM)")


def test_the_package_errors_are_the_builtin_types_callers_catch():
    from peft_motion.errors import DataFileNotFoundError, OutputDirError, UnsafeFileError
    from peft_motion.training.schema.config import ConfigError

    assert issubclass(DataError, ValueError) and issubclass(DataFileNotFoundError, FileNotFoundError)
    assert issubclass(UnsafeFileError, ValueError) and issubclass(OutputDirError, OSError)
    assert all(issubclass(t, PeftMotionError) for t in (ConfigError, DataError, UnsafeFileError, OutputDirError))
