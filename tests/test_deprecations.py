"""Public names and module paths that moved keep working for one release, each with a ``DeprecationWarning``."""

import importlib
import sys

import pytest

from peft_motion.tasks import training_forward
from peft_motion.training.schema import config
from peft_motion.training.schema.model_types import YNET_MOD_GROUP_ALIASES


OLD_MODULES = (
    "config",
    "data",
    "l5",
    "closed_loop",
    "closed_loop_metrics",
    "experiment",
    "protocol",
    "results",
    "statistics",
    "provenance",
    "lock",
)
"""The modules of ``peft_motion.training`` before its split into rooms."""


@pytest.mark.parametrize("old", OLD_MODULES)
def test_an_old_module_path_is_the_moved_module(old, monkeypatch):
    monkeypatch.delitem(sys.modules, f"peft_motion.training.{old}", raising=False)
    with pytest.warns(
        DeprecationWarning, match=rf"peft_motion.training.{old} moved to peft_motion.training\.\w+\.\w+;"
    ):
        module = importlib.import_module(f"peft_motion.training.{old}")
    new = module.__spec__.name
    assert new != f"peft_motion.training.{old}" and module is sys.modules[new] and hasattr(module, "__all__")


def test_moved_names_answer_with_a_warning():
    from peft_motion.training import trainer

    with pytest.warns(DeprecationWarning, match="model_outputs moved to peft_motion.tasks.training_forward"):
        assert trainer.model_outputs is training_forward
    with pytest.warns(DeprecationWarning, match="GROUP_ALIASES moved"):
        assert config.GROUP_ALIASES is YNET_MOD_GROUP_ALIASES
    with pytest.warns(DeprecationWarning, match="GROUP_FAMILIES moved"):
        assert config.GROUP_FAMILIES == {"ynet": "ynet", "ynet_mod": "ynet_mod", "vit_planner": "vit"}
    with pytest.raises(AttributeError, match="has no attribute 'NOT_A_NAME'"):
        config.NOT_A_NAME  # noqa: B018
