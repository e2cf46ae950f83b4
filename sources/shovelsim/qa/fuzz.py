"""Fuzz the C FMUs' FMI 2 API with atheris: ``python -m shovelsim.qa.fuzz NAME SECONDS``.

Each input drives one random call sequence against one FMU binary through raw ctypes: instantiate,
set inputs to random values (NaN, Inf, huge, tiny), set or get unknown value references, step with
random sizes (negative, NaN, at the wrong time), enter and exit modes out of order, get, set and free
FMU states, reset, terminate, free. The FMU must not crash, and after every accepted doStep its Real
outputs must be finite. Parameters keep their defaults (their ranges are checked by the API).

Atheris guides by the coverage of this Python harness; the C code is not instrumented (no clang
here), so for the FMUs this is randomised, not coverage-guided, fuzzing.
"""

from __future__ import annotations

import ctypes
import math
import sys

from fmpy import read_model_description

from shovelsim.codegen import build

VALUES = (0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300, 1e300, -1e300, math.inf, -math.inf, math.nan, 3.0e6, -3.0e6, 0.02)


class Target:
    """One FMU binary and its variables, bound with ctypes."""

    def __init__(self, name: str):
        tree = build.BUILD / name / "fmi2"
        self.md = read_model_description(str(tree))
        self.lib = ctypes.CDLL(str(build.binary(tree, name, 2)))
        self.resources = ((tree / "resources").as_uri() + "/").encode()
        vp, d, u, sz, i = ctypes.c_void_p, ctypes.c_double, ctypes.c_uint, ctypes.c_size_t, ctypes.c_int
        sig = {
            "fmi2Instantiate": (vp, [ctypes.c_char_p, i, ctypes.c_char_p, ctypes.c_char_p, vp, i, i]),
            "fmi2FreeInstance": (None, [vp]), "fmi2SetupExperiment": (i, [vp, i, d, d, i, d]),
            "fmi2EnterInitializationMode": (i, [vp]), "fmi2ExitInitializationMode": (i, [vp]),
            "fmi2DoStep": (i, [vp, d, d, i]), "fmi2Terminate": (i, [vp]), "fmi2Reset": (i, [vp]),
            "fmi2SetReal": (i, [vp, ctypes.POINTER(u), sz, ctypes.POINTER(d)]),
            "fmi2GetReal": (i, [vp, ctypes.POINTER(u), sz, ctypes.POINTER(d)]),
            "fmi2SetBoolean": (i, [vp, ctypes.POINTER(u), sz, ctypes.POINTER(i)]),
            "fmi2GetFMUstate": (i, [vp, ctypes.POINTER(vp)]), "fmi2SetFMUstate": (i, [vp, vp]),
            "fmi2FreeFMUstate": (i, [vp, ctypes.POINTER(vp)]),
        }
        self.f = {}
        for fname, (restype, argtypes) in sig.items():
            fn = getattr(self.lib, fname)
            fn.restype, fn.argtypes = restype, argtypes
            self.f[fname] = fn
        LOGGER = ctypes.CFUNCTYPE(None, vp, ctypes.c_char_p, i, ctypes.c_char_p, ctypes.c_char_p)
        ALLOC = ctypes.CFUNCTYPE(vp, sz, sz)
        FREE = ctypes.CFUNCTYPE(None, vp)

        class Callbacks(ctypes.Structure):
            _fields_ = [("logger", LOGGER), ("allocateMemory", ALLOC), ("freeMemory", FREE),
                        ("stepFinished", vp), ("componentEnvironment", vp)]

        libc = ctypes.CDLL(None)
        libc.calloc.restype, libc.calloc.argtypes = vp, [sz, sz]
        libc.free.argtypes = [vp]
        self._keep = [LOGGER(lambda *a: None), ALLOC(lambda n, s: libc.calloc(n, s)), FREE(lambda p: libc.free(p))]
        self.callbacks = Callbacks(self._keep[0], self._keep[1], self._keep[2], None, None)
        self.reals_in = [v.valueReference for v in self.md.modelVariables if v.causality == "input" and v.type == "Real"]
        self.bools_in = [v.valueReference for v in self.md.modelVariables if v.causality == "input" and v.type == "Boolean"]
        self.reals_out = [v.valueReference for v in self.md.modelVariables if v.causality == "output" and v.type == "Real"]
        self.max_vr = max(v.valueReference for v in self.md.modelVariables)

    def instantiate(self):
        return self.f["fmi2Instantiate"](b"fuzz", 1, self.md.guid.encode(), self.resources, ctypes.byref(self.callbacks), 0, 0)


def one_sequence(target: Target, data) -> None:
    """Run the call sequence the fuzz input describes; raise AssertionError on a non-finite output."""
    f = target.f
    c = target.instantiate()
    if not c:
        raise AssertionError("instantiate failed with a valid GUID")
    t, state = 0.0, ctypes.c_void_p()
    outputs = (ctypes.c_double * len(target.reals_out))()
    out_vr = (ctypes.c_uint * len(target.reals_out))(*target.reals_out)
    try:
        for _ in range(data.ConsumeIntInRange(1, 60)):
            op = data.ConsumeIntInRange(0, 11)
            if op == 0:
                f["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0)
                f["fmi2EnterInitializationMode"](c)
                f["fmi2ExitInitializationMode"](c)
            elif op == 1 and target.reals_in:
                vr = target.reals_in[data.ConsumeIntInRange(0, len(target.reals_in) - 1)]
                value = VALUES[data.ConsumeIntInRange(0, len(VALUES) - 1)] * (1.0 + data.ConsumeProbability())
                f["fmi2SetReal"](c, (ctypes.c_uint * 1)(vr), 1, (ctypes.c_double * 1)(value))
            elif op == 2 and target.bools_in:
                vr = target.bools_in[data.ConsumeIntInRange(0, len(target.bools_in) - 1)]
                f["fmi2SetBoolean"](c, (ctypes.c_uint * 1)(vr), 1, (ctypes.c_int * 1)(data.ConsumeIntInRange(0, 1)))
            elif op in (3, 4, 5):
                h = (0.001, 0.01, 0.0137, 0.1, -0.01, 0.0, math.nan, math.inf)[data.ConsumeIntInRange(0, 7)]
                when = t if data.ConsumeBool() or op != 5 else t + 1.0  # sometimes the wrong time
                if f["fmi2DoStep"](c, when, h, 1) == 0:
                    t = when + h
                    if f["fmi2GetReal"](c, out_vr, len(target.reals_out), outputs) == 0:
                        bad = [target.reals_out[k] for k, x in enumerate(outputs) if not math.isfinite(x)]
                        if bad:
                            raise AssertionError(f"non-finite outputs (value references {bad}) after doStep at t={t}")
            elif op == 6:
                vr = data.ConsumeIntInRange(0, target.max_vr + 5)
                f["fmi2GetReal"](c, (ctypes.c_uint * 1)(vr), 1, (ctypes.c_double * 1)())
                f["fmi2SetReal"](c, (ctypes.c_uint * 1)(vr), 1, (ctypes.c_double * 1)(math.nan))
            elif op == 7:
                f["fmi2GetFMUstate"](c, ctypes.byref(state))
            elif op == 8 and state:
                f["fmi2SetFMUstate"](c, state)
                t = math.nan  # the time is the state's now: take it from the next accepted step
            elif op == 9:
                f["fmi2Reset"](c)
                t = 0.0
            elif op == 10:
                f["fmi2Terminate"](c)
            elif op == 11:
                f["fmi2ExitInitializationMode"](c)  # out of order in most states
            if math.isnan(t):
                t = 0.0
    finally:
        if state:
            f["fmi2FreeFMUstate"](c, ctypes.byref(state))
        f["fmi2FreeInstance"](c)


def main(argv: list[str]) -> int:
    import atheris

    name, seconds = argv[1], float(argv[2])
    target = Target(name)
    sequence = atheris.instrument_func(one_sequence)  # coverage of the harness's branches guides the search

    def test_one_input(raw: bytes) -> None:
        sequence(target, atheris.FuzzedDataProvider(raw))

    artifacts = build.BUILD / "fuzz" / name
    artifacts.mkdir(parents=True, exist_ok=True)
    atheris.Setup([argv[0], f"-max_total_time={int(max(1, seconds))}", "-rss_limit_mb=4096", "-print_final_stats=1",
                   "-seed=1", f"-artifact_prefix={artifacts}/"], test_one_input)
    atheris.Fuzz()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))


def fuzz_all(seconds: float) -> list[str]:
    """Fuzz every C FMU for `seconds` each in its own process; returns the failures' outputs."""
    import subprocess
    failures = []
    for name in build.C_FMUS:
        result = subprocess.run([sys.executable, "-m", "shovelsim.qa.fuzz", name, str(seconds)], capture_output=True,
                                text=True, cwd=build.ROOT, env={**__import__("os").environ,
                                                                "PYTHONPATH": str(build.SOURCES)})
        if result.returncode != 0:
            failures.append(f"{name}: exit {result.returncode}\n{result.stderr[-3000:]}")
    return failures
