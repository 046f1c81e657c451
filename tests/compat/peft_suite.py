"""PEFT's own custom-model suite with MoSA and PA rows: ``make peft-suite`` (not part of ``make test``).

Downloads the sdist of the installed peft version from the package registry (nothing of PEFT is kept in this
repository), adds MoSA and PA rows to the ``TEST_CASES`` table of its ``tests/test_custom_models.py``
programmatically, writes the ``tests/__init__.py`` and ``tests/conftest.py`` the sdist lacks, runs the tests of those
rows and prints a table by outcome. Every failure must be one of ``EXPECTED_FAILURES`` (listed with the reason);
anything else fails the run. The suite imports ``diffusers`` and ``datasets``: install them first
(``pip install diffusers datasets``; the Makefile target does).

    python tests/compat/peft_suite.py [--work DIR] [-k EXPR]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tarfile
import tempfile
import xml.etree.ElementTree as ET
from collections import Counter
from importlib.metadata import version
from pathlib import Path


# No row sets init_weights=False: the suite's tests assume an identity adapter at init and turn the init off
# themselves (testing_utils.set_init_weights_false) where they need a non-trivial one.
ROWS = """
import peft_motion  # noqa: E402  (registers MoSA and PA with PEFT)
from peft_motion import MoSAConfig, ParallelConfig  # noqa: E402

TEST_CASES += [
    ("Vanilla MLP 1 MoSA", "MLP", MoSAConfig, {"target_modules": ["lin0"]}),
    ("Vanilla MLP 2 MoSA", "MLP", MoSAConfig, {"target_modules": ["lin0", "lin1"]}),
    ("Vanilla MLP 3 MoSA", "MLP", MoSAConfig, {"target_modules": ["lin0"], "modules_to_save": ["lin1"]}),
    ("Vanilla MLP 4 MoSA", "MLP", MoSAConfig, {"target_modules": ["lin0"], "r": 4}),
    ("Vanilla MLP 5 MoSA", "MLP", MoSAConfig, {"target_modules": ["lin0"], "mosa_dropout": 0.1}),
    ("Conv2d 1 MoSA", "Conv2d", MoSAConfig, {"target_modules": ["conv2d"]}),
    ("Conv2d 2 MoSA", "Conv2d", MoSAConfig, {"target_modules": ["conv2d", "lin0"]}),
    ("Conv2d 3 MoSA", "Conv2d", MoSAConfig, {"target_modules": ["conv2d"], "conv_layout": "factorized"}),
    ("Conv2d 1x1 MoSA", "Conv2d1x1", MoSAConfig, {"target_modules": ["conv2d"]}),
    ("Conv2d 1 PA", "Conv2d", ParallelConfig, {"target_modules": ["conv2d"]}),
    ("Conv2d 2 PA", "Conv2d", ParallelConfig, {"target_modules": ["conv2d"], "modules_to_save": ["lin0"]}),
    ("Conv2d 1x1 PA", "Conv2d1x1", ParallelConfig, {"target_modules": ["conv2d"]}),
]
"""

CONFTEST = '''"""Written by peft_motion's tests/compat/peft_suite.py: the sdist ships no conftest."""


def pytest_configure(config):
    for marker in ("single_gpu_tests", "multi_gpu_tests", "regression", "bitsandbytes", "slow"):
        config.addinivalue_line("markers", f"{marker}: marker of PEFT's own suite")
'''

SELECT = "MoSAConfig or ParallelConfig"  # -k is case-insensitive: "PA" alone would match "parametrized"

EXPECTED_FAILURES = {
    # (pattern on the test id) -> why it fails and why that is the method's scope, not a bug
    r"test_conv2d_padding\[.*-same-rectangular-dilated-Conv2d \d MoSA-": (
        "the kernel layout (the authors' LoRA conv: delta W reshaped from a (c_out*k) x (c_in*k) product) needs a "
        "square kernel, and this case has a 2x4 one; the ValueError says to use conv_layout='factorized' for it. "
        "Y-Net has only 3x3 and 1x1 convs."
    ),
    r"\[(True-|False-)?ParallelConfig\]$": (
        "PA (the paper's parallel adapter) adapts Conv2d layers only; these tests build their own ParallelConfig "
        "targeting the MLP's Linear layers, which PA refuses with UnsupportedTargetError."
    ),
}


def fetch_sdist(work: Path) -> Path:
    """Download and unpack the sdist of the installed peft; returns its root folder."""
    peft_version = version("peft")
    root = work / f"peft-{peft_version}"
    if root.is_dir():
        return root
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "download",
            "--no-deps",
            "--no-binary",
            ":all:",
            f"peft=={peft_version}",
            "-d",
            str(work),
            "-q",
        ],
        check=True,
    )
    with tarfile.open(next(work.glob(f"peft-{peft_version}.tar.gz"))) as archive:
        archive.extractall(work, filter="data")
    return root


def add_rows(root: Path) -> Path:
    """Insert the MoSA / PA rows into the case table (before the tables derived from it are built)."""
    tests = root / "tests"
    path = tests / "test_custom_models.py"
    pristine = path.with_name(path.name + ".orig")  # the sdist's file, kept so that the rows are rewritten each run
    if not pristine.is_file():
        pristine.write_text(path.read_text())
    source = pristine.read_text()
    anchor = "ALL_PEFT_CONFIG_CLASSES = "
    if anchor not in source:
        raise SystemExit(f"{path}: no line starting {anchor!r}; this peft version's suite is laid out differently")
    path.write_text(source.replace(anchor, ROWS + "\n" + anchor, 1))
    (tests / "__init__.py").touch()
    (tests / "conftest.py").write_text(CONFTEST)
    return tests


def run(tests: Path, select: str) -> list[tuple[str, str, str]]:
    """(test id, outcome, message) of the selected tests."""
    report = tests.resolve() / "peft_motion_report.xml"
    report.unlink(missing_ok=True)
    # -o addopts=: PEFT's pyproject adds --cov options, which need pytest-cov (not a test dependency here).
    command = [sys.executable, "-m", "pytest", "tests/test_custom_models.py", "-q", "-k", select, "-o", "addopts="]
    finished = subprocess.run(
        [*command, "-p", "no:cacheprovider", f"--junitxml={report}"], cwd=tests.parent, check=False
    )
    if not report.is_file():
        raise SystemExit(f"pytest exited with {finished.returncode} before writing {report}: see its output above")
    results = []
    for case in ET.parse(report).getroot().iter("testcase"):
        name = f"{case.get('classname')}::{case.get('name')}"
        outcome, message = "passed", ""
        for tag in ("failure", "error", "skipped"):
            element = case.find(tag)
            if element is not None:
                outcome = {"failure": "failed", "error": "error", "skipped": "skipped"}[tag]
                message = (element.get("message") or "").splitlines()[0][:160] if element.get("message") else ""
        results.append((name, outcome, message))
    return results


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, default=None, help="folder for the sdist (default: a temporary one)")
    parser.add_argument("-k", dest="select", default=SELECT, help=f"pytest -k expression (default {SELECT!r})")
    args = parser.parse_args(argv)
    work = (args.work or Path(tempfile.mkdtemp(prefix="peft_suite_"))).resolve()
    work.mkdir(parents=True, exist_ok=True)
    tests = add_rows(fetch_sdist(work))
    results = run(tests, args.select)
    counts = Counter(outcome for _, outcome, _ in results)
    print(f"\nPEFT {version('peft')} custom-model suite, rows {args.select!r}:")
    print(" | ".join(f"{outcome} {counts[outcome]}" for outcome in ("passed", "failed", "error", "skipped")))
    unexpected = []
    for name, outcome, message in results:
        if outcome not in ("failed", "error"):
            continue
        reason = next((why for pattern, why in EXPECTED_FAILURES.items() if re.search(pattern, name)), None)
        print(f"  {'expected' if reason else 'UNEXPECTED'} {outcome}: {name}\n      {message}")
        if reason:
            print(f"      why: {reason}")
        else:
            unexpected.append(name)
    skipped = Counter(message for _, outcome, message in results if outcome == "skipped")
    for message, n in skipped.most_common():
        print(f"  skipped x{n}: {message}")
    print(f"{len(unexpected)} unexpected failures")
    return 1 if unexpected or not results else 0


if __name__ == "__main__":
    sys.exit(main())
