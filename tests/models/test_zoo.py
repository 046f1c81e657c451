"""``peft_motion.zoo``: entries, the trained ones, loading, clear errors; the timm name of a trained entry."""

import pytest
import timm
import torch
from ynet_testing import TINY_CHANNELS

from peft_motion import YNet, YNetConfig, zoo


@pytest.fixture
def tiny_zoo(tmp_path, monkeypatch):
    """A zoo with one trained entry (tiny weights, saved as the TrajNet entry) and one configuration-only entry."""
    torch.manual_seed(0)
    trained = YNet(YNetConfig.from_preset("sdd_shortterm", **TINY_CHANNELS))
    trained.save_pretrained(tmp_path / "ynet_sdd_trajnet")
    YNetConfig.from_preset("sdd_longterm").save_pretrained(tmp_path / "ynet_sdd_longterm")
    monkeypatch.setenv(zoo.ZOO_ENV, str(tmp_path))
    return tmp_path, trained


def test_list_and_load(tiny_zoo):
    _, trained = tiny_zoo
    assert zoo.list() == ["ynet_sdd_longterm", "ynet_sdd_trajnet"]
    assert zoo.list(trained=True) == ["ynet_sdd_trajnet"]
    loaded = zoo.load("ynet_sdd_trajnet")
    assert type(loaded) is YNet
    torch.testing.assert_close(loaded.state_dict(), trained.state_dict())
    with pytest.raises(FileNotFoundError, match="ships no weights.*from_official_checkpoint"):
        zoo.load("ynet_sdd_longterm")
    with pytest.raises(KeyError, match="no model-zoo entry 'nope'.*ynet_sdd_trajnet"):
        zoo.load("nope")


def test_timm_pretrained_loads_the_shipped_weights(tiny_zoo):
    root, trained = tiny_zoo
    overlay = {"file": str(root / "ynet_sdd_trajnet" / zoo.WEIGHTS_NAME)}  # the cfg's path is fixed at import
    model = timm.create_model("ynet_sdd_trajnet", pretrained=True, pretrained_cfg_overlay=overlay)
    assert model.config.encoder_channels == TINY_CHANNELS["encoder_channels"]
    torch.testing.assert_close(model.state_dict(), trained.state_dict())


def test_repository_zoo_lists_its_folders():
    names = zoo.list()
    assert "ynet_sdd_shortterm" in names and "ynet_mod_ind_longterm" in names
    for name in zoo.list(trained=True):
        assert (zoo.path(name) / "README.md").is_file()


def test_a_missing_local_path_names_itself_and_the_zoo_instead_of_the_hub(tiny_zoo, monkeypatch):
    root, _ = tiny_zoo
    monkeypatch.chdir(root.parent)
    typo = f"{root.name}/ynet_sdd_trajnt"  # its first folder exists here: a local path
    with pytest.raises(FileNotFoundError, match=r"ynet_sdd_trajnt: no such folder.*did you mean 'ynet_sdd_trajnet'"):
        YNet.from_pretrained(typo)
    for local in (str(root / "nope"), "./nope", "model_zoo/nope", "a/b/c"):
        with pytest.raises(FileNotFoundError, match="no such folder"):
            YNet.from_pretrained(local)
    zoo.check_local_path("user/model")  # a Hub repo id: left to transformers
    with pytest.raises(KeyError, match="did you mean 'ynet_sdd_trajnet'"):
        zoo.load("ynet_sdd_trajnt")


def test_an_adapter_of_a_zoo_base_records_the_entry_name_and_reloads_by_it(tiny_zoo, tmp_path, monkeypatch):
    import json

    import peft.utils.save_and_load as peft_saving
    from peft import PeftModel, get_peft_model

    from peft_motion import MoSAConfig

    root, trained = tiny_zoo
    monkeypatch.chdir(tmp_path)
    hub_lookups = []
    monkeypatch.setattr(peft_saving, "check_file_exists_on_hf_hub", lambda *args, **kw: hub_lookups.append(args))
    base = YNet.from_pretrained(root / "ynet_sdd_trajnet")  # loaded by its path
    model = get_peft_model(base, MoSAConfig(r=1, groups=["encoder"]))
    model.save_pretrained(tmp_path / "adapter")
    saved = json.loads((tmp_path / "adapter" / "adapter_config.json").read_text())
    assert saved["base_model_name_or_path"] == "ynet_sdd_trajnet"  # portable: not this machine's path
    by_name = YNet.from_pretrained("ynet_sdd_trajnet")  # an entry name loads the zoo's folder
    torch.testing.assert_close(by_name.state_dict(), trained.state_dict())
    reloaded = PeftModel.from_pretrained(by_name, tmp_path / "adapter")
    assert reloaded.peft_config["default"].to_dict()["base_model_name_or_path"] == "ynet_sdd_trajnet"
    monkeypatch.chdir(tmp_path / "adapter")  # where the entry's name is no folder
    reloaded.save_pretrained(tmp_path / "again")  # in memory the zoo's folder: saving asks no Hub
    assert json.loads((tmp_path / "again" / "adapter_config.json").read_text())["base_model_name_or_path"] == (
        "ynet_sdd_trajnet"
    )
    assert hub_lookups == []
    other = YNet(YNetConfig.from_preset("sdd_shortterm", **TINY_CHANNELS))
    other.save_pretrained(tmp_path / "elsewhere" / "mine")  # tmp_path is the zoo
    mine = YNet.from_pretrained(tmp_path / "elsewhere" / "mine")
    recorded = get_peft_model(mine, MoSAConfig(r=1, groups=["encoder"])).peft_config["default"]
    assert recorded.base_model_name_or_path == mine.name_or_path  # not a zoo folder: as transformers recorded it
