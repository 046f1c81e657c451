"""Benchmark results log (append-only, resumable) and the paper-style tables."""

import csv

import pytest

from peft_motion.training.benchmark.results import (
    GENERALIZATION,
    OWN_DOMAIN,
    ResultsLog,
    run_id,
    summarize,
    write_tables,
)


def _record(method, n, seed, fde, trainable=7):
    return {
        "method": method,
        "n_target": n,
        "seed": seed,
        "metrics": {"min_fde_20": fde, "min_ade_20": fde / 2},
        "trainable": trainable,
    }


def test_log_appends_one_line_per_run_and_loads_by_run_id(tmp_path):
    log = ResultsLog(tmp_path / "results.jsonl")
    log.append(_record("mosa", 10, 1, 4.0))
    log.append(_record("mosa", 10, 2, 6.0))
    assert (tmp_path / "results.jsonl").read_text().count("\n") == 2
    assert set(log.load()) == {run_id("mosa", 10, 1), run_id("mosa", 10, 2)}


def test_torn_last_line_is_ignored_and_next_append_starts_a_fresh_line(tmp_path):
    log = ResultsLog(tmp_path / "results.jsonl")
    log.append(_record("full", 10, 1, 4.0))
    with open(log.path, "a") as handle:
        handle.write('{"method": "full", "n_tar')  # a crash mid-write
    with pytest.warns(UserWarning, match="results.jsonl:2: skipping"):
        assert list(log.load()) == [run_id("full", 10, 1)]
    log.append(_record("full", 10, 2, 5.0))
    with pytest.warns(UserWarning):
        assert set(log.load()) == {run_id("full", 10, 1), run_id("full", 10, 2)}


def test_summary_is_mean_and_population_std_over_seeds():
    stats = summarize([_record("mosa", 10, 1, 4.0), _record("mosa", 10, 2, 6.0)], "min_fde_20")
    assert stats[("mosa", 10)] == {"mean": 5.0, "std": 1.0, "runs": 2, "trainable": 7}


def test_tables_have_generalization_row_params_and_every_n(tmp_path):
    records = [_record(GENERALIZATION, 0, 1, 9.0, 0), _record(GENERALIZATION, 0, 2, 11.0, 0)]
    records += [
        _record(m, n, s, 4.0 + s, 100 if m == "full" else 3)
        for m in ("full", "mosa")
        for n in (10, 20)
        for s in (1, 2)
    ]
    md_path, csv_path, markdown = write_tables(records, tmp_path)
    assert md_path.read_text() == markdown
    assert "| generalization error (no adaptation) | 0 | 10.00 ± 1.00 | 10.00 ± 1.00 |" in markdown
    assert "| full | 100 | 5.50 ± 0.50 | 5.50 ± 0.50 |" in markdown
    assert "| mosa | 3 |" in markdown and "Top-20 FDE" in markdown and "Top-20 ADE" in markdown
    rows = list(csv.DictReader(csv_path.open()))
    assert {(r["method"], r["n_target"], r["metric"]) for r in rows} >= {("mosa", "20", "min_ade_20")}
    assert float(next(r for r in rows if r["method"] == "full" and r["metric"] == "min_ade_20")["mean"]) == 2.75


def test_reference_rows_come_first_and_methods_without_an_n_show_a_dash(tmp_path):
    records = [_record(OWN_DOMAIN, 0, 1, 3.0, 0), _record(GENERALIZATION, 0, 1, 9.0, 0)]
    records += [_record("mosa", n, 1, 5.0) for n in (10, 30)] + [_record("mosa_r3", 30, 1, 4.0)]
    references = {"constant velocity (1 guess)": {"min_fde_20": 40.0, "min_ade_20": 20.0}}
    _, csv_path, markdown = write_tables(records, tmp_path, references=references)
    fde = markdown.split("\n\n")[1]  # the FDE table's rows
    lines = [line for line in fde.splitlines() if line.startswith("| ") and not line.startswith("| method")]
    assert lines[0] == "| constant velocity (1 guess) | 0 | 40.00 | 40.00 |"
    assert lines[1] == "| base on its own domain (source test) | 0 | 3.00 ± 0.00 | 3.00 ± 0.00 |"
    assert lines[2].startswith("| generalization error (no adaptation) |")
    assert lines[4] == "| mosa_r3 | 7 | — | 4.00 ± 0.00 |"
    rows = list(csv.DictReader(csv_path.open()))
    assert any(r["method"] == "constant velocity (1 guess)" and r["metric"] == "min_ade_20" for r in rows)


def test_tables_say_which_machines_computed_their_rows_and_nothing_for_logs_without_it(tmp_path):
    records = [_record(GENERALIZATION, 0, 1, 9.0, 0), _record("mosa", 10, 1, 5.0), _record("mosa", 10, 2, 6.0)]
    assert "Computed on" not in write_tables(records, tmp_path)[2]  # an older log: its tables stay as they were
    amx = {"cpu": "Intel Xeon", "native_bf16": True, "device": "cpu", "torch": "2.14.1"}
    avx2 = {"cpu": "AMD EPYC", "native_bf16": False, "device": "cpu", "torch": "2.14.1"}
    records[1]["machine"], records[2]["machine"] = amx, avx2
    markdown = write_tables(records, tmp_path)[2]
    assert markdown.count("Computed on") == 1
    assert (
        "Computed on: Intel Xeon, native bf16 (1 row); AMD EPYC, no native bf16 (1 row); 1 row logged without it."
        in markdown
    )


def test_a_cell_with_fewer_runs_than_the_table_says_so_and_full_cells_do_not(tmp_path):
    records = [{**_record(GENERALIZATION, 0, 1, 9.0, 0), "split": split} for split in (1, 2, 3)]
    records.append({**_record(OWN_DOMAIN, 0, 1, 3.0, 0), "split": 1})  # one run by design, never marked
    records += [{**_record("full", n, 1, 5.0 + split), "split": split} for n in (10, 30) for split in (1, 2, 3)]
    records += [{**_record("mosa", 10, 1, 6.0 + split), "split": split} for split in (1, 2, 3)]
    records.append({**_record("mosa", 30, 1, 8.0), "split": 1})  # a benchmark still running: split 1 only
    markdown = write_tables(records, tmp_path)[2]
    fde = markdown.split("\n\n")[1]
    assert "| mosa | 7 | 8.00 ± 0.82 | 8.00 ± 0.00 (1 of 3 runs) |" in fde
    assert "| full | 7 | 7.00 ± 0.82 | 7.00 ± 0.82 |" in fde
    assert "base on its own domain (source test) | 0 | 3.00 ± 0.00 | 3.00 ± 0.00 |" in fde
    assert "A cell marked (k of 3 runs) averages fewer runs than the table's 3 splits × 1 seeds" in markdown
    complete = [r for r in records if not (r["method"] == "mosa" and r["n_target"] == 30)]
    assert "of 3 runs" not in write_tables(complete, tmp_path)[2]


def test_a_metric_measured_on_fewer_rows_by_design_is_counted_over_those_rows(tmp_path):
    records = []
    for split in (1, 2, 3):
        for record in (_record(GENERALIZATION, 0, 1, 5.0 + split, 0), _record("full", 10, 1, 5.0 + split)):
            if split == 1:  # e.g. a closed loop run on one split's scenes only
                record["metrics"]["closed_loop_ade"] = 2.0
            records.append({**record, "split": split})
    markdown = write_tables(records, tmp_path, metrics=("min_fde_20", "closed_loop_ade"))[2]
    assert "| full | 7 | 2.00 ± 0.00 |" in markdown and "of 3 runs" not in markdown
