"""The quick part of the fuzzing (make check-robust fuzzes 30 s per FMU): random FMI call sequences with
random values into every C FMU for 2 s each: no crash, no non-finite output after an accepted step."""

from __future__ import annotations

import math

import pytest

from shovelsim.qa import fuzz


def test_every_c_fmu_survives_random_call_sequences():
    assert fuzz.fuzz_all(2.0) == []


class Scripted:
    """A fuzzed-data stand-in that replays fixed choices, to check the harness can fail."""

    def __init__(self, ints):
        self.ints = list(ints)

    def ConsumeIntInRange(self, lo, hi):
        return self.ints.pop(0) if self.ints else lo

    def ConsumeProbability(self):
        return 0.0

    def ConsumeBool(self):
        return True


def test_the_harness_reports_a_non_finite_output(monkeypatch):
    target = fuzz.Target("LoadPinSensor")
    real_get = target.f["fmi2GetReal"]

    def poisoned(c, vrs, n, values):
        status = real_get(c, vrs, n, values)
        values[0] = math.nan
        return status
    target.f["fmi2GetReal"] = poisoned
    # initialise, then one step of 1 ms
    with pytest.raises(AssertionError, match="non-finite outputs"):
        fuzz.one_sequence(target, Scripted([2, 0, 3, 0]))
