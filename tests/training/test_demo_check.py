"""The demo's self-check against its documented numbers (``peft_motion.training.benchmark.demo_check``)."""

import json
from pathlib import Path

import pytest

from peft_motion.training.benchmark.demo_check import (
    DEMO_TOLERANCE,
    check_cells,
    config_digest,
    demo_check,
    load_reference,
    make_reference,
    read_table_cells,
    reference_path,
)
from peft_motion.training.benchmark.results import GENERALIZATION, OWN_DOMAIN, write_tables


REPO = Path(__file__).resolve().parents[2]
CONFIG_TEXT = "# the demo\nname: demo\noutput_dir: runs/demo\ndata: {root: runs/demo/world, split_seed: 1}\n"


def _record(method, n, seed, fde):
    return {"method": method, "n_target": n, "seed": seed, "metrics": {"min_fde_20": fde, "min_ade_20": fde / 2}}


@pytest.fixture
def table(tmp_path):
    """A benchmark's ``table.csv`` as ``write_tables`` writes it: reference rows and two methods at N = 10, 20."""
    records = [_record(GENERALIZATION, 0, s, 100.0 + s) for s in (1, 2, 3)]
    records += [_record(OWN_DOMAIN, 0, s, 15.0) for s in (1, 2, 3)]
    for method, base in (("full", 70.0), ("mosa", 60.0)):
        records += [_record(method, n, s, base + n / 10 + 0.3 * s) for n in (10, 20) for s in (1, 2, 3)]
    references = {"constant velocity (1 guess)": {"min_fde_20": 160.0, "min_ade_20": 66.0}}
    _, csv_path, _ = write_tables(records, tmp_path / "run", references=references)
    return csv_path


@pytest.fixture
def config(tmp_path):
    path = tmp_path / "demo.yaml"
    path.write_text(CONFIG_TEXT)
    return path


def _reference(table, config, **shifts):
    """The reference of ``table`` with each ``(method, n_target, metric)`` of ``shifts`` moved by its value."""
    reference = make_reference(read_table_cells(table), config, "bf16", DEMO_TOLERANCE)
    for cell in reference["cells"]:
        cell["mean"] += shifts.get(f"{cell['method']}/{cell['n_target']}/{cell['metric']}", 0.0)
    return reference


def test_table_cells_are_read_per_method_n_and_metric(table):
    cells = read_table_cells(table)
    assert cells["constant velocity (1 guess)", 0, "min_fde_20"] == {"mean": 160.0, "std": 0.0}
    assert cells[GENERALIZATION, 0, "min_fde_20"]["mean"] == pytest.approx(102.0)
    assert ("mosa", 20, "min_ade_20") in cells and ("mosa", 30, "min_ade_20") not in cells


def test_same_table_passes_and_counts_every_cell(table, config):
    reference = _reference(table, config)
    result = check_cells(read_table_cells(table), reference)
    assert result.passed and result.checked == len(reference["cells"]) > 10
    assert result.summary() == f"demo check: all {result.checked} cells within tolerance"


def test_differences_within_tolerance_pass(table, config):
    shifts = {"full/10/min_fde_20": 0.99, "mosa/20/min_ade_20": -0.99, f"{GENERALIZATION}/0/min_fde_20": 0.04}
    assert check_cells(read_table_cells(table), _reference(table, config, **shifts)).passed


def test_one_adapted_cell_outside_fails_naming_it(table, config):
    cells = read_table_cells(table)
    assert cells["mosa", 20, "min_fde_20"]["std"] < DEMO_TOLERANCE["adapted_floor"]  # the floor applies
    result = check_cells(cells, _reference(table, config, **{"mosa/20/min_fde_20": 1.2}))
    assert not result.passed and len(result.outside) == 1
    assert "mosa N=20 FDE" in result.outside[0] and "off by -1.20" in result.outside[0]
    assert "1 of" in result.summary() and "outside tolerance" in result.summary()


def test_adapted_tolerance_grows_with_the_cells_seed_std(table, config):
    reference = _reference(table, config)
    cell = next(
        c for c in reference["cells"] if (c["method"], c["n_target"], c["metric"]) == ("full", 10, "min_fde_20")
    )
    cell["std"] = 3.0
    cell["mean"] += 2.9
    assert check_cells(read_table_cells(table), reference).passed
    cell["mean"] += 0.2
    assert not check_cells(read_table_cells(table), reference).passed


def test_rows_without_training_are_tight_whatever_their_std(table, config):
    cells = read_table_cells(table)
    assert cells[GENERALIZATION, 0, "min_fde_20"]["std"] > 0.5
    for name in (GENERALIZATION, OWN_DOMAIN, "constant velocity (1 guess)"):
        result = check_cells(cells, _reference(table, config, **{f"{name}/0/min_ade_20": 0.06}))
        assert not result.passed and f"{name} ADE" in result.outside[0]


def test_a_missing_cell_is_reported_and_fails(table, config):
    cells = read_table_cells(table)
    reference = _reference(table, config)
    del cells["full", 20, "min_ade_20"]
    result = check_cells(cells, reference)
    assert not result.passed and result.missing == ["full N=20 ADE"]
    assert "1 missing (full N=20 ADE)" in result.summary()


def test_digest_ignores_comments_and_paths_but_not_values(config, tmp_path):
    moved = tmp_path / "moved.yaml"
    moved.write_text(CONFIG_TEXT.replace("# the demo", "# elsewhere").replace("runs/demo", "/tmp/else"))
    changed = tmp_path / "changed.yaml"
    changed.write_text(CONFIG_TEXT.replace("split_seed: 1", "split_seed: 2"))
    assert config_digest(moved) == config_digest(config) != config_digest(changed)


def test_check_applies_only_to_the_reference_config_and_precision(table, config, tmp_path):
    reference_path = tmp_path / "demo_reference.json"
    reference_path.write_text(json.dumps(_reference(table, config, **{"mosa/10/min_fde_20": 5.0})))
    lines, passed = demo_check(config, "bf16", table, reference_path)
    assert not passed and "mosa N=10 FDE" in lines[0] and "FAILED" in lines[-1]
    other = tmp_path / "other.yaml"
    other.write_text(CONFIG_TEXT.replace("split_seed: 1", "split_seed: 2"))
    for args in ((other, "bf16", table, reference_path), (config, "fp32", table, reference_path)):
        lines, passed = demo_check(*args)
        assert passed and lines[0].startswith("demo check: does not apply")
    lines, passed = demo_check(config, "bf16", table, tmp_path / "absent.json")
    assert passed and "no reference at" in lines[0]


def test_a_broken_reference_names_its_file_and_field(table, config, tmp_path):
    reference = _reference(table, config)
    del reference["tolerance"]["adapted_floor"]
    path = tmp_path / "reference.json"
    path.write_text(json.dumps(reference))
    with pytest.raises(ValueError, match=r"reference.json: field 'tolerance.adapted_floor'"):
        load_reference(path)


@pytest.mark.parametrize("precision", ["bf16", "fp32"])
def test_shipped_reference_is_for_the_shipped_demo_config_and_its_precision(precision):
    config = REPO / "experiments" / "demo.yaml"
    path = reference_path(config, precision)
    assert path == REPO / "experiments" / f"demo_reference_{precision}.json"
    reference = load_reference(path)
    assert reference["config_digest"] == config_digest(config)
    assert reference["precision"] == precision
    assert reference["tolerance"] == DEMO_TOLERANCE


def test_the_demo_command_checks_against_the_reference_of_the_precision_it_ran_in(table, config, monkeypatch, capsys):
    from types import SimpleNamespace

    import peft_motion.precision
    from peft_motion.training import commands
    from peft_motion.training.benchmark import protocol

    monkeypatch.setattr(commands, "_load", lambda args: SimpleNamespace(path=config, precision="auto"))
    monkeypatch.setattr(commands, "_data", lambda config: None)
    monkeypatch.setattr(commands, "_print_benchmark", lambda result: None)
    monkeypatch.setattr(protocol, "run_benchmark", lambda config, data: SimpleNamespace(table_csv=table))
    for precision, shift in (("bf16", 0.0), ("fp32", 5.0)):
        reference = _reference(table, config, **{"mosa/10/min_fde_20": shift})
        reference_path(config, precision).write_text(json.dumps({**reference, "precision": precision}))
    for precision, status in (("bf16", 0), ("fp32", 1)):
        monkeypatch.setattr(peft_motion.precision, "resolve_precision", lambda *args, ran=precision: ran)
        assert commands._demo(SimpleNamespace(check=True)) == status
        assert f"demo_reference_{precision}.json" in capsys.readouterr().out.splitlines()[-1]
