"""The model-zoo folders match the presets and the generator that writes them."""

import importlib.util
from pathlib import Path

import pytest
from transformers import AutoConfig

from peft_motion import YNetConfig, YNetModConfig


ZOO = Path(__file__).resolve().parents[2] / "model_zoo"
FOLDERS = [(arch, preset) for arch in ("ynet", "ynet_mod") for preset in YNetConfig.preset_names]


def _configs_equal(a, b):
    def strip(config):
        return {k: v for k, v in config.to_dict().items() if k not in ("transformers_version", "_name_or_path")}

    return strip(a) == strip(b)


@pytest.mark.parametrize("arch, preset", FOLDERS)
def test_zoo_config_is_the_preset(arch, preset):
    config_cls = {"ynet": YNetConfig, "ynet_mod": YNetModConfig}[arch]
    loaded = AutoConfig.from_pretrained(ZOO / f"{arch}_{preset}")
    assert type(loaded) is config_cls
    assert _configs_equal(loaded, config_cls.from_preset(preset))
    card = (ZOO / f"{arch}_{preset}" / "README.md").read_text()
    assert "import peft_motion" in card and "from_official_checkpoint" in card


def test_zoo_is_up_to_date_with_its_generator(tmp_path):
    spec = importlib.util.spec_from_file_location("build_model_zoo", ZOO / "build_model_zoo.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    folders = module.build(tmp_path)
    assert sorted(f.name for f in folders) == sorted(f"{a}_{p}" for a, p in FOLDERS)
    for folder in folders:
        assert (folder / "README.md").read_text() == (ZOO / folder.name / "README.md").read_text(), folder.name
        assert _configs_equal(AutoConfig.from_pretrained(folder), AutoConfig.from_pretrained(ZOO / folder.name))


def test_zoo_index_lists_every_entry_and_says_how_to_load_it():
    index = (ZOO / "README.md").read_text()
    entries = sorted(folder.name for folder in ZOO.iterdir() if (folder / "config.json").is_file())
    assert "ynet_sdd_trajnet" in entries
    for name in entries:
        assert f"[`{name}`]({name}/README.md)" in index, name
    assert "peft_motion.zoo.load" in index and "from_official_checkpoint" in index
