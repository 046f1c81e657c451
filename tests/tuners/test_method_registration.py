"""MoSA and PA are real PEFT methods: own PeftType members, prefixes, idempotent registration, fresh processes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from peft import PeftConfig, get_peft_model
from peft.mapping import PEFT_TYPE_TO_CONFIG_MAPPING, PEFT_TYPE_TO_PREFIX_MAPPING, PEFT_TYPE_TO_TUNER_MAPPING
from peft.utils import PeftType
from tuner_cases import CASES

import peft_motion
from peft_motion import MoSAConfig, MoSAModel, ParallelConfig, ParallelModel
from peft_motion.tuners.base import extend_peft_type, register_peft_method


def test_importing_peft_motion_registers_both_methods_in_a_fresh_process():
    script = (
        "import json, peft_motion\n"
        "from peft.utils import PeftType\n"
        "from peft.mapping import PEFT_TYPE_TO_CONFIG_MAPPING, PEFT_TYPE_TO_PREFIX_MAPPING\n"
        "print(json.dumps({t: [PeftType(t).value, PEFT_TYPE_TO_CONFIG_MAPPING[PeftType[t]].__name__,\n"
        "                      PEFT_TYPE_TO_PREFIX_MAPPING[PeftType[t]], t in list(PeftType)] for t in ('MOSA', 'PARALLEL')}))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], check=True, capture_output=True, text=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == {
        "MOSA": ["MOSA", "MoSAConfig", "mosa_", True],
        "PARALLEL": ["PARALLEL", "ParallelConfig", "parallel_", True],
    }


def test_registration_is_idempotent():
    member = PeftType.MOSA
    assert extend_peft_type("mosa") is member
    for _ in range(2):
        register_peft_method(name="mosa", config_cls=MoSAConfig, model_cls=MoSAModel, prefix="mosa_")
        register_peft_method(name="parallel", config_cls=ParallelConfig, model_cls=ParallelModel, prefix="parallel_")
    assert PEFT_TYPE_TO_TUNER_MAPPING[PeftType.MOSA] is MoSAModel
    assert PEFT_TYPE_TO_CONFIG_MAPPING[PeftType.PARALLEL] is ParallelConfig
    assert PEFT_TYPE_TO_PREFIX_MAPPING[PeftType.MOSA] == "mosa_"
    assert PeftType("MOSA") is member and PeftType["MOSA"] is member
    assert PeftType._member_names_.count("MOSA") == 1


def test_configs_carry_their_own_peft_type():
    assert MoSAConfig().peft_type is PeftType.MOSA
    assert ParallelConfig().peft_type is PeftType.PARALLEL


@pytest.mark.parametrize(
    "make_model", [case.make_model for case in CASES] + [peft_motion.YNet, peft_motion.YNetMod], ids=str
)
def test_no_base_parameter_name_contains_a_method_prefix(make_model):
    model = make_model() if make_model in {c.make_model for c in CASES} else make_model(make_model.config_class())
    for name, _ in model.named_parameters():
        assert "mosa_" not in name and "parallel_" not in name


def test_model_status_and_config_round_trip_keep_the_mosa_type_and_groups(tmp_path):
    model = get_peft_model(peft_motion.YNetMod(peft_motion.YNetModConfig()), MoSAConfig(r=3, groups=["agent"]))
    assert model.get_model_status().peft_types == {"default": "MOSA"}
    model.save_pretrained(tmp_path)
    config = PeftConfig.from_pretrained(tmp_path)
    assert isinstance(config, MoSAConfig)
    assert (config.r, config.groups, config.peft_type) == (3, ["agent"], PeftType.MOSA)
