"""The README's Python runs as written, in a fresh process (no peft_motion imported beforehand)."""

import os
import re
import subprocess
import sys
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]


def test_readme_python_blocks_run_as_written(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", (REPO / "README.md").read_text(), flags=re.DOTALL)
    assert blocks, "the README has no Python block"
    script = tmp_path / "readme.py"
    script.write_text("\n".join(blocks) + "\nprint('README OK')\n")
    done = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "README OK" in done.stdout
    assert "trainable params: 8,190" in done.stdout
    assert (tmp_path / "adapters" / "cyclist" / "adapter_config.json").is_file()
    assert (tmp_path / "adapters" / "truck" / "adapter_model.safetensors").is_file()
    assert (tmp_path / "adapters" / "own" / "cyclist" / "adapter_model.safetensors").is_file()
    assert list((tmp_path / "runs" / "cyclist").glob("checkpoint-*/cyclist/adapter_model.safetensors"))


def test_readme_cli_line_names_every_command():
    from peft_motion.cli import build_parser

    line = re.search(r"`peft-motion ([a-z|]+) --help`", (REPO / "README.md").read_text())
    (commands,) = [action.choices for action in build_parser()._actions if action.dest == "command"]
    assert line and line.group(1).split("|") == list(commands)


def test_visualize_titles_name_the_runs_method_n_and_seed():
    from peft_motion.training.commands import run_label

    assert run_label(Path("out/adapt/mosa/n10/seed1/model")) == "mosa, N=10, seed 1"
    assert run_label(Path("out/runs/full/n4/seed3")) == "full, N=4, seed 3"
    assert run_label(Path("model_zoo/ynet_sdd_trajnet")) == "ynet_sdd_trajnet"
    assert run_label(Path("somewhere/model")) == "somewhere"


def test_tutorials_point_at_the_config_that_runs_on_the_shipped_data():
    text = (REPO / "tutorials" / "03_few_shot_protocol.ipynb").read_text()
    assert "benchmark experiments/sdd_ped_to_biker_real.yaml" in text
    assert "benchmark experiments/sdd_ped_to_biker.yaml" not in text


def test_without_import_peft_motion_the_libraries_say_what_the_readme_quotes(tmp_path):
    from peft import get_peft_model

    from peft_motion import MoSAConfig, YNet, YNetConfig

    channels = {"encoder_channels": [4, 4, 8, 8, 8], "decoder_channels": [8, 8, 8, 4, 4]}
    base = YNet(YNetConfig.from_preset("sdd_shortterm", **channels))
    base.save_pretrained(tmp_path / "base")
    get_peft_model(base, MoSAConfig(r=1, groups=["encoder"])).save_pretrained(tmp_path / "adapter")
    script = (
        "import torch\nfrom transformers import AutoModel\nfrom peft import PeftModel\n"
        "for load in (lambda: AutoModel.from_pretrained('base'), "
        "lambda: PeftModel.from_pretrained(torch.nn.Linear(1, 1), 'adapter')):\n"
        "    try:\n        load()\n    except Exception as error:\n        print(type(error).__name__, error)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, check=True)
    readme = (REPO / "README.md").read_text()
    assert "does not recognize this architecture" in done.stdout and "does not recognize this architecture" in readme
    assert "KeyError 'MOSA'" in done.stdout and "`KeyError: 'MOSA'`" in readme


DOCUMENTED_PATH = re.compile(
    r"\b(?:bench|experiments|tutorials|model_zoo|peft_motion|tests)/[A-Za-z0-9_./-]*[A-Za-z0-9_]"
)


def test_every_repository_path_the_docs_and_configs_name_exists():
    """A file renamed or never written leaves no dangling pointer in a README, a config, a script or a notebook."""
    documents = []
    for folder, subfolders, files in os.walk(REPO):
        subfolders[:] = [name for name in subfolders if name not in {".venv", "runs", ".git", "build"}]
        documents += [
            Path(folder) / name
            for name in files
            if name.endswith((".md", ".yaml", ".sh", ".ipynb")) or name in ("Makefile", "pyproject.toml")
        ]
    assert any(path.name == "sdd_trajnet.yaml" for path in documents)
    dangling = sorted(
        f"{path.relative_to(REPO)}: {named}"
        for path in documents
        for named in set(DOCUMENTED_PATH.findall(path.read_text()))
        if not (REPO / named).exists()
    )
    assert not dangling, "paths named but absent:\n" + "\n".join(dangling)
