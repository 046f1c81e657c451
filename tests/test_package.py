"""The package contract: one import registers everything, and the CLI and README commands exist."""

import re
import subprocess
import sys
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]


def test_one_import_registers_models_and_methods_in_a_fresh_process():
    code = (
        "import peft_motion, timm\n"
        "from transformers import AutoConfig, AutoModel\n"
        "from peft import PeftType\n"
        "from peft.mapping import PEFT_TYPE_TO_TUNER_MAPPING\n"
        "model = AutoModel.from_config(AutoConfig.for_model('ynet_mod'))\n"
        "print(type(model).__name__, sorted(timm.list_models('ynet*')), PeftType('MOSA').value,\n"
        "      PEFT_TYPE_TO_TUNER_MAPPING['MOSA'].__name__)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.startswith("YNetMod ")
    assert "'ynet_sdd_shortterm'" in out and "'ynet_mod_ind_longterm'" in out
    assert out.rstrip().endswith("MOSA MoSAModel")


def test_cli_lists_every_command():
    out = subprocess.run(
        [sys.executable, "-m", "peft_motion.cli", "--help"], capture_output=True, text=True, check=True
    ).stdout
    commands = set(re.search(r"\{([^}]*)\}", out).group(1).split(","))
    assert {"prepare", "synth", "pretrain", "adapt", "evaluate", "benchmark", "demo"} <= commands


def test_readme_shows_the_two_commands_that_ci_and_make_provide():
    readme = (REPO / "README.md").read_text()
    assert readme.index("make demo") < readme.index("make test")
    makefile = (REPO / "Makefile").read_text()
    assert re.search(r"^demo:", makefile, re.MULTILINE) and re.search(r"^test:", makefile, re.MULTILINE)
    assert "make test" in (REPO / ".ci" / "run").read_text()
