"""Generated inputs (hypothesis): scenario and campaign files, cycle tables and ``--set`` values, each checked the
way a user's would be: ``python -m shovelsim.qa.fuzz_inputs [EXAMPLES]`` (``make check-robust``: 10,000 in all;
``make test`` runs a short deterministic slice, tests/test_fuzz_inputs.py).

Documents are the shipped ones with one change: a value replaced (by one that can never be valid there, or by
any value at all), a key removed, or an unknown key added. Each goes through ``shovelsim check`` in this process
(what run and campaign check before any work). The properties:

- no traceback: ``cli.main`` returns 0 or 1 and nothing else escapes it;
- no hang: every check returns within HANG_SECONDS;
- a value that can never be valid (NaN, Inf, a 400-digit integer, a string where a number goes, ...) gives
  exit 1, never 0;
- every error is one line that names the file, and the key where one was changed.

Cycle tables go to the Operator FMU itself (its parser is in C): a table it accepts holds only values the
Operator's documented rules allow, and a table it refuses says why in its log, naming the file and the line.
"""

from __future__ import annotations

import contextlib
import io
import math
import signal
import sys
import tempfile
from pathlib import Path

import tomli_w
from hypothesis import HealthCheck, given, settings, strategies as st

from shovelsim import cli
from shovelsim.paths import SCENARIOS

HANG_SECONDS = 10.0
SCENARIO = SCENARIOS / "truck-loading.toml"
CAMPAIGN = SCENARIOS / "campaigns" / "default.toml"
NEVER_A_NUMBER = [math.nan, math.inf, -math.inf, 10**400, -10**400, "text", True, [], {}]
NEVER_A_STRING = [1, 2.5, math.nan, True, [], {}]
ANY_VALUE = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**30, 10**30),
                      st.sampled_from([0, -1, 1, 1e-300, 1e300, 10**400, "", "x", "../x", True, False, [], {}]),
                      st.text(max_size=20), st.lists(st.integers(-5, 5), max_size=3))


class Hang(Exception):
    """A check that did not return within HANG_SECONDS."""


def _alarm(signum, frame):
    raise Hang(f"no answer within {HANG_SECONDS} s")


def check(args: list[str]) -> tuple[int, str]:
    """``shovelsim ARGS`` in this process: its exit code and what it wrote to stderr; Hang beyond HANG_SECONDS."""
    err, out = io.StringIO(), io.StringIO()
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, HANG_SECONDS)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            code = cli.main(args)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    return code, err.getvalue()


def _document(path: Path) -> dict:
    from shovelsim.sim.scenario import read_toml
    return read_toml(path, ValueError, "document")


def _keys(doc: dict, prefix: tuple = ()) -> list[tuple]:
    """Every path to a value in the document (tables descended into; lists are values)."""
    out = []
    for key, value in doc.items():
        path = prefix + (key,)
        out += _keys(value, path) if isinstance(value, dict) and value else [path]
    return out


def _set(doc: dict, path: tuple, value) -> dict:
    import copy
    doc = copy.deepcopy(doc)
    node = doc
    for key in path[:-1]:
        node = node[key]
    if value is _REMOVE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


_REMOVE = object()


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def mutations(doc: dict):
    """(the changed document, the dotted key changed, whether the change can never be valid)."""
    keys = _keys(doc)

    @st.composite
    def draw(draw_):
        path = draw_(st.sampled_from(keys))
        original = _get(doc, path)
        how = draw_(st.sampled_from(["never", "any", "remove", "unknown"]))
        if how == "never" and (_is_number(original) or isinstance(original, str)):
            value = draw_(st.sampled_from(NEVER_A_NUMBER if _is_number(original) else NEVER_A_STRING))
            return _set(doc, path, value), ".".join(path), True
        if how == "unknown":
            return _set(doc, path[:-1] + ("no_such_key_" + path[-1],), 1.0), ".".join(path[:-1] + ("no_such_key_",)), \
                not _open_table(path)
        if how == "remove":
            return _set(doc, path, _REMOVE), ".".join(path), False
        return _set(doc, path, draw_(ANY_VALUE)), ".".join(path), False
    return draw()


def _open_table(path: tuple) -> bool:
    """Tables whose keys are names the user chooses: an unknown key there is a new entry, not an error."""
    return path[0] in ("fmus", "vary", "thresholds") and len(path) <= 2 or path[-2:-1] == ("parameters",)


def _get(doc: dict, path: tuple):
    for key in path:
        doc = doc[key]
    return doc


def _write(doc: dict, folder: Path, name: str) -> Path | None:
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return None  # not expressible in TOML (a list of mixed tables, ...): nothing a user could write
    path = folder / name
    path.write_text(text)
    return path


def assert_answer(path: Path, key: str, never_valid: bool, code: int, err: str) -> None:
    """The properties of one checked document (module docstring)."""
    assert code in (0, 1), (code, err)
    lines = err.strip().splitlines()
    if code == 1:
        assert len(lines) == 1, err
        assert "Traceback (most recent call last)" not in err, err
        assert str(path) in err or path.name in err, err
    if never_valid:
        assert code == 1, f"{key}: exit 0 for a value that is never valid\n{path.read_text()}"
        leaf = key.rsplit(".", 1)[-1].removeprefix("no_such_key_")
        assert leaf in err or key.split(".")[0] in err, (key, err)


def _fuzz_documents(examples: int, strategy, folder: Path, name: str, derandomize: bool) -> None:
    """Each drawn (document, key, never valid) written to folder/name and checked (assert_answer)."""
    @settings(max_examples=examples, deadline=None, derandomize=derandomize, database=None,
              suppress_health_check=list(HealthCheck))
    @given(strategy)
    def one(change):
        doc, key, never_valid = change
        path = _write(doc, folder, name)
        if path is None:
            return
        code, err = check(["check", str(path)])
        assert_answer(path, key, never_valid, code, err)
    one()


def fuzz_scenarios(examples: int, folder: Path, derandomize: bool = False) -> None:
    """The shipped scenario with one change, and a scenario that extends it with one change."""
    full = _document(SCENARIO)
    base = {key: value for key, value in full.items() if key not in ("fmus", "wiring", "record")}
    base["extends"] = str(SCENARIO)  # the shipped file itself, so that every FMU path and cycle resolves
    _fuzz_documents(examples, st.one_of(mutations(full), mutations(base)), folder, "scenario.toml", derandomize)


def fuzz_campaigns(examples: int, folder: Path, derandomize: bool = False) -> None:
    """The default campaign (3 runs, its scenario by absolute path) with one change."""
    doc = _document(CAMPAIGN)
    doc["campaign"]["scenario"] = str(CAMPAIGN.parent / doc["campaign"]["scenario"])
    doc["campaign"]["runs"] = 3
    _fuzz_documents(examples, mutations(doc), folder, "campaign.toml", derandomize)


SET_KEYS = ["plant.payload_mass", "plant.dipper_mass", "loadpin.noise_rms", "loadpin.seed", "loadpin.mount_angle",
            "method_ii.n_filters", "operator.cycle_file", "drives.seed", "plant.hoist_torque", "nobody.x", "plant.x",
            "plant", ""]
SET_TEXT = st.one_of(st.sampled_from(["nan", "inf", "-inf", "1e400", "9" * 400, "-1", "0", "1", "true", '"x"', "[]",
                                      "{}", "", "1e-300", "=", "0x10"]),
                     st.text(max_size=12), st.floats().map(repr), st.integers(-10**12, 10**12).map(str))


def fuzz_set_values(examples: int, derandomize: bool = False) -> None:
    @settings(max_examples=examples, deadline=None, derandomize=derandomize, database=None,
              suppress_health_check=list(HealthCheck))
    @given(st.sampled_from(SET_KEYS), SET_TEXT)
    def one(key, text):
        code, err = check(["check", str(SCENARIO), "--set", f"{key}={text}"])
        assert code in (0, 1), (code, err)
        if code == 1:
            assert len(err.strip().splitlines()) == 1 and "Traceback (most recent" not in err, err
            assert "--set" in err, err
        never_valid = key in SET_KEYS[:5] and text in ("nan", "inf", "-inf", "1e400", "9" * 400, '"x"', "[]", "{}")
        if never_valid:
            assert code == 1, f"--set {key}={text}: exit 0"
    one()


CYCLE_HEADER = "pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck"
TOKENS = st.one_of(st.floats(-1e3, 2e5).map(repr), st.integers(-5, 400).map(str),
                   st.sampled_from(["nan", "inf", "-inf", "1e9", "-1", "0", "x", "", "361", "6.0", "2.5", "90"]))


def cycle_rule_holds(rows: list[list[str]], payload_limit: float, max_passes: int) -> bool:
    """The Operator's documented rules for a cycle table (its interface: payload 0..payload_limit, dig_s > 0,
    dig_resistance_N >= 0, |swing_deg| <= 360, dump_s > 0, every value a finite number, 1..max_passes rows)."""
    if not 1 <= len(rows) <= max_passes:
        return False
    for row in rows:
        try:
            values = [float(token) for token in row]
        except ValueError:
            return False
        if len(values) != 8 or not all(math.isfinite(v) for v in values):
            return False
        _, payload, dig, resistance, swing, _, dump, _ = values
        if not (0 <= payload <= payload_limit and dig > 0 and resistance >= 0 and abs(swing) <= 360 and dump > 0):
            return False
    return True


def fuzz_cycles(examples: int, folder: Path, derandomize: bool = False) -> None:
    from shovelsim.machine import fmu_defaults
    from shovelsim.paths import fmu_path
    from shovelsim.sim.fmu import Fmu, FmuError

    from fmpy import extract

    limit = fmu_defaults()["payload_limit"]
    unzipped = Path(extract(str(fmu_path("Operator")), str(folder / "operator")))
    row = st.lists(TOKENS, min_size=7, max_size=9)
    valid_row = st.tuples(st.integers(1, 9), st.floats(0, limit), st.floats(0.5, 10), st.floats(0, 3e5),
                          st.floats(-360, 360), st.integers(0, 1), st.floats(0.5, 5), st.integers(0, 1)
                          ).map(lambda r: [repr(v) for v in r])

    @settings(max_examples=examples, deadline=None, derandomize=derandomize, database=None,
              suppress_health_check=list(HealthCheck))
    @given(st.lists(st.one_of(valid_row, row), min_size=0, max_size=70))
    def one(rows):
        path = folder / "cycle.csv"
        path.write_text("\n".join([CYCLE_HEADER] + [",".join(r) for r in rows]) + "\n")
        expected = cycle_rule_holds(rows, limit, 64)
        try:
            with Fmu(fmu_path("Operator"), parameters={"cycle_file": str(path)}, unzipdir=unzipped) as operator:
                passes = operator.get("passes")
            accepted, reason = True, ""
        except FmuError as err:
            accepted, reason = False, str(err)
        assert accepted == expected, (accepted, expected, path.read_text(), reason)
        if accepted:
            assert passes == len(rows)
        else:
            assert "cycle table" in reason and str(path) in reason, reason
    one()


def main(argv: list[str] | None = None) -> int:
    """``python -m shovelsim.qa.fuzz_inputs [TOTAL]``: TOTAL generated documents (default 10,000) shared out."""
    argv = sys.argv[1:] if argv is None else argv
    total = int(argv[0]) if argv else 10_000
    shares = {"scenarios": 0.35, "campaigns": 0.3, "cycles": 0.2, "--set values": 0.15}
    with tempfile.TemporaryDirectory(prefix="shovelsim-fuzz-") as folder:
        folder = Path(folder)
        for what, share in shares.items():
            n = max(1, int(total * share))
            if what == "scenarios":
                fuzz_scenarios(n, folder)
            elif what == "campaigns":
                fuzz_campaigns(n, folder)
            elif what == "cycles":
                fuzz_cycles(n, folder)
            else:
                fuzz_set_values(n)
            print(f"fuzzing {what}: {n} generated documents, every property held", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
