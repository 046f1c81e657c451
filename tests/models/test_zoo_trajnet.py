"""The shipped TrajNet bases (``model_zoo/ynet_sdd_trajnet``, 128-px crops; ``ynet_sdd_trajnet_192``, continued on
192-px crops; ``ynet_mod_sdd_trajnet_192``, Y-Net-Mod by the same recipe): they load as documented and forecast real
test tracks at the crop they were trained on.

The check evaluates a fixed subset of the SDD TrajNet test split (every 14th track: 203 tracks from all 17 test
videos), one sampling round, bf16 where the CPU has it, against bounds set from the numbers measured in the model
cards with a margin; and against constant velocity on the same tracks.
"""

import os
import warnings
from pathlib import Path

import pytest
import timm
import torch

from peft_motion import YNet, YNetMod, zoo
from peft_motion.baselines import constant_velocity_errors


REPO = Path(__file__).resolve().parents[2]
# entry -> (its class, its training config, top-20 ADE / FDE bounds in px on the subset, no TTST, one round)
ENTRIES = {
    "ynet_sdd_trajnet": (YNet, "sdd_trajnet.yaml", 11.5, 19.0),  # measured 8.82 / 13.66
    "ynet_sdd_trajnet_192": (YNet, "sdd_trajnet_192.yaml", 11.0, 17.5),  # measured 8.57 / 12.95 (the card)
    "ynet_mod_sdd_trajnet_192": (YNetMod, "sdd_trajnet_192.yaml", 11.0, 17.5),  # measured 8.41 / 12.79 (the card)
}


@pytest.mark.parametrize("name", list(ENTRIES))
def test_entry_loads_through_every_documented_door(name):
    entry = REPO / "model_zoo" / name
    model = ENTRIES[name][0].from_pretrained(entry)
    assert (entry / "model.safetensors").stat().st_size < 8 * 2**20
    torch.testing.assert_close(zoo.load(name).state_dict(), model.state_dict())
    timm_model = timm.create_model(name, pretrained=True)
    torch.testing.assert_close(timm_model.state_dict(), model.state_dict())
    assert name in zoo.list(trained=True)


@pytest.mark.real_data
@pytest.mark.parametrize("name", list(ENTRIES))
def test_shipped_base_forecasts_the_trajnet_test_tracks(name, tmp_path, monkeypatch):
    root = Path(os.environ.get("PEFT_MOTION_DATA_ROOT", REPO.parent / "shared" / "data"))
    if not (root / "sdd_trajnet" / "test").is_dir() or not (root / "sdd" / "masks").is_dir():
        pytest.skip(f"the SDD TrajNet split or the SDD masks are not under {root} (set PEFT_MOTION_DATA_ROOT)")
    from peft_motion.training.benchmark.experiment import evaluate, evaluation_trainer, model_config
    from peft_motion.training.datasets.windows import build_experiment_data
    from peft_motion.training.schema.config import load_experiment_config

    monkeypatch.setenv("PEFT_MOTION_CACHE", str(tmp_path / "cache"))
    model_class, config_name, ade_bound, fde_bound = ENTRIES[name]
    config = load_experiment_config(REPO / "experiments" / config_name)
    config.model.type = model_class.config_class.model_type
    config.output_dir, config.show_progress, config.precision = tmp_path, False, "auto"
    config.data.root = str(root / "sdd_trajnet")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # nexus_2 has no mask; some test goals lie outside the crop
        data = build_experiment_data(config, model_config(config))
    subset = data.dataset(data.source_test.indices[::14])
    assert len(subset.indices) == 203
    trainer = evaluation_trainer(
        model_class.from_pretrained(REPO / "model_zoo" / name), config, data.collator, tmp_path / "eval"
    )
    metrics = evaluate(trainer, subset, num_rounds=1)
    cv = constant_velocity_errors(data.windows, subset.indices)
    assert metrics["min_ade_20"] <= ade_bound and metrics["min_fde_20"] <= fde_bound, metrics
    assert metrics["min_fde_20"] < 0.6 * cv["min_fde_1"]
