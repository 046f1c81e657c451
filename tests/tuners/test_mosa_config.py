"""MoSAConfig / ParallelConfig: every field documented, defaults as the authors', bad values explained."""

from __future__ import annotations

import dataclasses

import pytest
from peft import PeftConfig

from peft_motion import MoSAConfig, ParallelConfig


@pytest.mark.parametrize("config_cls", [MoSAConfig, ParallelConfig])
def test_every_method_field_has_help_metadata_and_a_docstring_entry(config_cls):
    own = [f for f in dataclasses.fields(config_cls) if f.name not in {f.name for f in dataclasses.fields(PeftConfig)}]
    assert own
    for f in own:
        assert f.metadata.get("help"), f"{f.name} has no help metadata"
        assert f"    {f.name} (`" in config_cls.__doc__, f"{f.name} is not documented in the docstring"


def test_defaults_reproduce_the_authors_adapter():
    config = MoSAConfig()
    assert (config.r, config.conv_layout, config.qkv_parts, config.init_weights) == (1, "kernel", ("q", "v"), True)
    assert MoSAConfig(r=3).scaling == pytest.approx(1 / 3)
    assert MoSAConfig(r=4, mosa_alpha=8).scaling == 2.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"r": 0}, "positive integer"),
        ({"r": -2}, "positive integer"),
        ({"r": 1.5}, "positive integer"),
        ({"mosa_alpha": 0}, "mosa_alpha"),
        ({"mosa_dropout": 1.0}, r"\[0, 1\)"),
        ({"conv_layout": "lora"}, "conv_layout"),
        ({"bias": "some"}, "bias"),
        ({"init_weights": "xavier"}, "init_weights"),
        ({"qkv_parts": ("q", "x")}, "qkv_parts"),
        ({"qkv_parts": ("q", "q")}, "qkv_parts"),
        ({"groups": []}, "non-empty"),
        ({"groups": ["agent"], "target_modules": "encoder.*"}, "regex"),
        ({"target_parameters": ["w"]}, "target_parameters"),
        ({"task_type": "SEQ_CLS"}, "task_type"),
    ],
)
def test_bad_mosa_config_values_raise_with_what_to_do(kwargs, message):
    with pytest.raises(ValueError, match=message):
        MoSAConfig(**kwargs)


def test_single_group_string_and_qkv_order_are_normalised():
    config = MoSAConfig(groups="agent", qkv_parts=("v", "q"), target_modules=["a", "b"])
    assert config.groups == ["agent"]
    assert config.qkv_parts == ("q", "v")
    assert config.target_modules == {"a", "b"}


def test_parallel_config_rejects_non_boolean_init():
    with pytest.raises(TypeError, match="init_weights"):
        ParallelConfig(init_weights="gaussian")
