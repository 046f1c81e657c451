"""``make peft-suite``'s script without the download: the rows go into the case table once per run, from the
sdist's own file, and each listed expected failure matches the tests it explains and no other."""

import importlib.util
import re
from pathlib import Path

import pytest


SCRIPT = Path(__file__).with_name("peft_suite.py")


@pytest.fixture(scope="module")
def suite():
    spec = importlib.util.spec_from_file_location("peft_suite", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_rows_are_inserted_once_before_the_derived_tables_however_often_it_runs(suite, tmp_path):
    tests = tmp_path / "tests"
    tests.mkdir()
    original = "TEST_CASES = []\nALL_PEFT_CONFIG_CLASSES = sorted(TEST_CASES)\n"
    (tests / "test_custom_models.py").write_text(original)
    for _ in range(2):
        suite.add_rows(tmp_path)
    text = (tests / "test_custom_models.py").read_text()
    assert text.count("TEST_CASES += [") == 1
    assert text.index("TEST_CASES += [") < text.index("ALL_PEFT_CONFIG_CLASSES")
    assert (tests / "test_custom_models.py.orig").read_text() == original
    assert (tests / "__init__.py").is_file() and "pytest_configure" in (tests / "conftest.py").read_text()
    assert "init_weights" not in suite.ROWS  # the suite flips the init itself where it wants a non-identity adapter


def test_a_suite_laid_out_differently_is_refused_with_the_file_named(suite, tmp_path):
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_custom_models.py").write_text("TEST_CASES = []\n")
    with pytest.raises(SystemExit, match="test_custom_models.py: no line starting 'ALL_PEFT_CONFIG_CLASSES = '"):
        suite.add_rows(tmp_path)


CUSTOM = "tests.test_custom_models.TestPeftCustomModel::"


@pytest.mark.parametrize(
    ("test_id", "expected"),
    [
        (CUSTOM + "test_conv2d_padding[True-same-rectangular-dilated-Conv2d 1 MoSA-Conv2d-MoSAConfig-kw32]", True),
        (
            "tests.test_custom_models.TestRequiresGrad::test_loading_model_requires_grad_set_correctly[False-ParallelConfig]",
            True,
        ),
        (CUSTOM + "test_set_requires_grad[ParallelConfig]", True),
        (CUSTOM + "test_conv2d_padding[True-same-odd-Conv2d 2 MoSA-Conv2d-MoSAConfig-kw33]", False),
        (CUSTOM + "test_disable_adapters[Conv2d 2 PA-Conv2d-ParallelConfig-kw352]", False),
    ],
)
def test_expected_failures_match_only_the_tests_they_explain(suite, test_id, expected):
    assert any(re.search(pattern, test_id) for pattern in suite.EXPECTED_FAILURES) is expected
