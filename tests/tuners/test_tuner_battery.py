"""One battery of PEFT-method checks over the table of cases in ``tuner_cases.py`` (MoSA both layouts, PA; tiny
Conv2d/Linear models, Y-Net, Y-Net-Mod, a tiny timm ViT), in the style of PEFT's own custom-model tests."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from peft import get_peft_model
from peft.tuners.tuners_utils import BaseTunerLayer
from tuner_cases import CASES, CASES_BY_NAME, output_of


TESTS_DIR = Path(__file__).parent


@pytest.fixture(params=CASES, ids=[case.name for case in CASES])
def case(request):
    return request.param


def trained_like(case, **overrides):
    """A PEFT model of ``case`` whose adapter is not a no-op (``init_weights=False``), in eval mode."""
    return get_peft_model(case.base_model(), case.config(init_weights=False, **overrides)).eval()


def assert_differs(a: torch.Tensor, b: torch.Tensor) -> None:
    assert (a - b).abs().max() > 1e-4, "the adapter had no effect, so the comparison proves nothing"


def test_adapter_is_identity_at_init(case):
    base = case.base_model()
    inputs = case.inputs()
    expected = output_of(base, inputs)
    model = get_peft_model(base, case.config()).eval()
    assert model.base_model.targeted_module_names
    torch.testing.assert_close(output_of(model, inputs), expected, rtol=0, atol=1e-6)
    assert_differs(output_of(trained_like(case), inputs), expected)


def test_optimizer_step_changes_only_adapter_parameters(case):
    model = trained_like(case).train()
    prefix = model.base_model.prefix
    before = {name: p.detach().clone() for name, p in model.named_parameters()}
    # Adam's step does not shrink with the gradient (deep stages of the tiny Y-Net get ~1e-10)
    optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-2, eps=1e-20)
    output_of(model, case.inputs()).pow(2).mean().backward()
    optimizer.step()
    adapter_names = [name for name in before if prefix in name]
    assert adapter_names
    for name, param in model.named_parameters():
        if prefix in name:
            assert not torch.equal(param, before[name]), f"{name} did not change"
        else:
            assert torch.equal(param, before[name]), f"frozen {name} changed"
            assert param.grad is None, f"frozen {name} got a weight gradient"


@pytest.fixture(scope="module")
def reloaded(tmp_path_factory):
    """Save every case's adapter, reload all of them in one fresh Python process; name -> (saved, reloaded, dir)."""
    root = tmp_path_factory.mktemp("reload")
    expected = {}
    for case in CASES:
        torch.save(case.base_model().state_dict(), root / f"{case.name}-base.pt")
        model = trained_like(case)
        model.save_pretrained(root / case.name)
        expected[case.name] = output_of(model, case.inputs()).detach()
    script = (
        "import sys, torch\n"
        "torch.set_num_threads(1)\n"
        "import peft_motion\n"
        "from peft import PeftModel\n"
        "from tuner_cases import CASES_BY_NAME, output_of\n"
        "root = sys.argv[1]\n"
        "outputs = {}\n"
        "for name in sys.argv[2:]:\n"
        "    case = CASES_BY_NAME[name]\n"
        "    torch.manual_seed(12345)  # another seed: nothing may be re-initialised on load\n"
        "    base = case.make_model().eval()\n"
        "    base.load_state_dict(torch.load(f'{root}/{name}-base.pt', weights_only=True))\n"
        "    model = PeftModel.from_pretrained(base, f'{root}/{name}').eval()\n"
        "    outputs[name] = output_of(model, case.inputs()).detach()\n"
        "torch.save(outputs, f'{root}/outputs.pt')\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS_DIR), os.environ.get("PYTHONPATH", "")])}
    subprocess.run(
        [sys.executable, "-c", script, str(root), *CASES_BY_NAME], check=True, env=env, capture_output=True, text=True
    )
    outputs = torch.load(root / "outputs.pt", weights_only=True)
    return {name: (expected[name], outputs[name], root / name) for name in CASES_BY_NAME}


def test_save_pretrained_then_from_pretrained_in_fresh_process_gives_same_outputs(case, reloaded):
    saved, loaded, folder = reloaded[case.name]
    assert {"adapter_config.json", "adapter_model.safetensors"} <= {p.name for p in folder.iterdir()}
    config = json.loads((folder / "adapter_config.json").read_text())
    assert config["peft_type"] == case.config_cls.method_type
    torch.testing.assert_close(loaded, saved, rtol=0, atol=1e-6)


def test_merged_equals_unmerged_including_merge_and_unload(case):
    model = trained_like(case)
    inputs = case.inputs()
    unmerged = output_of(model, inputs)
    with model.disable_adapter():
        assert_differs(unmerged, output_of(model, inputs))
    model.merge_adapter()
    torch.testing.assert_close(output_of(model, inputs), unmerged, rtol=1e-4, atol=1e-5)
    model.unmerge_adapter()
    torch.testing.assert_close(output_of(model, inputs), unmerged, rtol=1e-4, atol=1e-5)
    plain = model.merge_and_unload()
    assert not any(isinstance(m, BaseTunerLayer) for m in plain.modules())
    assert not any(model.base_model.prefix in name for name, _ in plain.named_parameters())
    torch.testing.assert_close(output_of(plain, inputs), unmerged, rtol=1e-4, atol=1e-5)


def test_disabled_adapter_equals_base(case):
    base = case.base_model()
    inputs = case.inputs()
    expected = output_of(base, inputs)
    model = get_peft_model(base, case.config(init_weights=False)).eval()
    with model.disable_adapter():
        torch.testing.assert_close(output_of(model, inputs), expected, rtol=0, atol=1e-6)
    assert_differs(output_of(model, inputs), expected)


def test_add_set_and_delete_adapters(case):
    model = trained_like(case)
    inputs = case.inputs()
    default = output_of(model, inputs)
    model.add_adapter("other", case.config(init_weights=False))
    model.set_adapter("other")
    other = output_of(model, inputs)
    assert_differs(other, default)
    trainable = [name for name, p in model.named_parameters() if p.requires_grad]
    assert trainable and all(".other" in name for name in trainable)
    model.set_adapter("default")
    torch.testing.assert_close(output_of(model, inputs), default, rtol=0, atol=1e-6)
    model.delete_adapter("other")
    assert list(model.peft_config) == ["default"]
    assert not any(".other" in name for name, _ in model.named_parameters())
    torch.testing.assert_close(output_of(model, inputs), default, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="missing"):
        model.delete_adapter("missing")


def test_mixed_batch_routes_each_sample_to_its_adapter(case):
    model = trained_like(case)
    model.add_adapter("other", case.config(init_weights=False))
    model.eval()  # PEFT versions differ in the training mode they give a newly added adapter
    inputs = case.inputs()
    expected = {}
    for name in ("default", "other"):
        model.set_adapter(name)
        expected[name] = output_of(model, inputs)
    with model.disable_adapter():
        expected["__base__"] = output_of(model, inputs)
    names = ["default", "other", "__base__"]
    mixed = output_of(model, inputs, adapter_names=names)
    for i, name in enumerate(names):
        torch.testing.assert_close(mixed[i], expected[name][i], rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="non-existing"):
        output_of(model, inputs, adapter_names=["default", "typo", "__base__"])
