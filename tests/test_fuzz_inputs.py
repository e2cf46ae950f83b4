"""A short deterministic slice of the generated-input fuzzer (shovelsim.qa.fuzz_inputs; make check-robust runs
10,000 documents): scenario and campaign files with one change, --set values and cycle tables, each checked as a
user's would be (no traceback, no hang, no exit 0 for a value that is never valid, one line naming file and key)."""

from __future__ import annotations

import pytest

from shovelsim.qa import fuzz_inputs

EXAMPLES = 60


def test_generated_scenarios(tmp_path):
    fuzz_inputs.fuzz_scenarios(EXAMPLES, tmp_path, derandomize=True)


def test_generated_campaigns(tmp_path):
    fuzz_inputs.fuzz_campaigns(EXAMPLES, tmp_path, derandomize=True)


def test_generated_set_values():
    fuzz_inputs.fuzz_set_values(EXAMPLES, derandomize=True)


def test_generated_cycle_tables(tmp_path):
    fuzz_inputs.fuzz_cycles(EXAMPLES, tmp_path, derandomize=True)


@pytest.mark.parametrize("rows, holds", [
    ([["1", "90000.0", "6.0", "150000.0", "90.0", "0", "2.5", "1"]], True),
    ([["1", "1e9", "6.0", "150000.0", "90.0", "0", "2.5", "1"]], False),
    ([["1", "nan", "6.0", "150000.0", "90.0", "0", "2.5", "1"]], False),
    ([["1", "90000.0", "0", "150000.0", "90.0", "0", "2.5", "1"]], False),
    ([["1", "90000.0", "6.0", "150000.0", "361", "0", "2.5", "1"]], False),
    ([], False),
])
def test_the_fuzzers_cycle_oracle_is_the_operators_documented_rule(rows, holds):
    assert fuzz_inputs.cycle_rule_holds(rows, 240000.0, 64) == holds


def test_a_check_that_does_not_return_is_a_hang(monkeypatch):
    monkeypatch.setattr(fuzz_inputs, "HANG_SECONDS", 0.2)
    monkeypatch.setattr(fuzz_inputs.cli, "main", lambda args: __import__("time").sleep(5))
    with pytest.raises(fuzz_inputs.Hang):
        fuzz_inputs.check(["check", "x"])
