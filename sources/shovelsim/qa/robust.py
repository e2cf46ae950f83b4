"""Memory-safety checks of the C FMUs (``make check-robust``), beyond ``make test``:

1. every FMU's binary under valgrind memcheck, through ``tests/robust/fmu_lifecycle.c`` (instantiate,
   initialise, step, FMU state get/set/serialize/deserialize, reset, free; three instances, three
   rounds): zero errors, zero leaks;
2. the truck-loading closed loop for 30 s with all C FMUs built with AddressSanitizer and UBSan;
3. the atheris fuzzer (shovelsim.qa.fuzz) on every C FMU for 30 s each: no crash, no non-finite output;
4. the generated-input fuzzer (shovelsim.qa.fuzz_inputs) over 10,000 scenario, campaign, cycle and --set documents.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from fmpy import read_model_description

from shovelsim.codegen import build

HARNESS = build.ROOT / "tests" / "robust" / "fmu_lifecycle.c"
C_HOST = build.ROOT / "tests" / "robust" / "fmu_run.c"  # a plain C importer: run an FMU to a stop time
WORK = build.BUILD / "robust"


def _compile(source: Path, name: str) -> Path:
    WORK.mkdir(parents=True, exist_ok=True)
    exe = WORK / name
    subprocess.run(["gcc", "-std=c99", "-g", "-O1", "-Wall", "-Wextra", "-Werror", "-D_DEFAULT_SOURCE", "-I",
                    str(build.FMI_HEADERS), str(source), "-o", str(exe), "-ldl"], check=True)
    return exe


def lifecycle_binary() -> Path:
    return _compile(HARNESS, "fmu_lifecycle")


def c_host_binary() -> Path:
    """tests/robust/fmu_run.c compiled: ``fmu_run BINARY GUID RESOURCE_URI STOP STEP [rVR=V | bVR=0|1 | oVR]...``."""
    return _compile(C_HOST, "fmu_run")


def valgrind(name: str, exe: Path) -> tuple[bool, str]:
    tree = build.BUILD / name / "fmi2"
    md = read_model_description(str(tree))
    vrs = [str(v.valueReference) for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    so = build.binary(tree, name, 2)
    cmd = ["valgrind", "--quiet", "--error-exitcode=3", "--leak-check=full", "--show-leak-kinds=definite,indirect,possible",
           "--errors-for-leak-kinds=definite,indirect,possible", str(exe), str(so), md.guid,
           (tree / "resources").as_uri() + "/", *vrs]
    result = subprocess.run(cmd, capture_output=True, text=True)
    return result.returncode == 0, (result.stdout + result.stderr).strip()


def sanitized_closed_loop(stop_time: float = 30.0) -> tuple[bool, str]:
    out = WORK / "asan"
    shutil.rmtree(out, ignore_errors=True)
    for name in build.C_FMUS:
        tree = build.stage(name, 2, out / "trees" / name)
        build.compile_tree(tree, name, 2, extra_flags=["-fsanitize=address,undefined", "-fno-omit-frame-pointer", "-g", "-O1"])
        build.zip_tree(tree, out / f"{name}.fmu")
    text = build.ROOT.joinpath("scenarios", "truck-loading.toml").read_text()
    for name in build.C_FMUS:
        text = text.replace(f'fmu = "{name}"', f'fmu = "{out / (name + ".fmu")}"')
    scenario_file = out / "truck-loading-asan.toml"
    scenario_file.write_text(text)
    code = (f"import sys; sys.path.insert(0, {str(build.SOURCES)!r})\n"
            "from shovelsim.sim import scenario, master\n"
            f"sc = scenario.load({str(scenario_file)!r}); sc.stop_time = {stop_time}\n"
            "r = master.run(sc, progress=False)\nprint('closed loop under ASan/UBSan: ok')\n")
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=0:halt_on_error=1", UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1",
               LD_PRELOAD=" ".join(subprocess.run(["gcc", f"-print-file-name={lib}"], capture_output=True, text=True).stdout.strip()
                                   for lib in ("libasan.so", "libubsan.so")))
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    return result.returncode == 0, (result.stdout + result.stderr).strip()[-2000:]


def main() -> int:
    if not shutil.which("valgrind"):
        print("valgrind is not installed (apt-get install valgrind)", file=sys.stderr)
        return 2
    failures = 0
    exe = lifecycle_binary()
    for name in build.C_FMUS:
        ok, text = valgrind(name, exe)
        print(f"valgrind memcheck {name}: {'ok' if ok else 'FAILED'}")
        if not ok:
            print(text)
            failures += 1
    ok, text = sanitized_closed_loop()
    print(text if ok else f"closed loop under ASan/UBSan: FAILED\n{text}")
    failures += not ok
    for name in build.C_FMUS:  # the sanitized binaries replaced the staged ones: build them again
        build.build(name, 2)
    from shovelsim.qa.fuzz import fuzz_all
    fuzz_failures = fuzz_all(30.0)
    print(f"fuzzing every C FMU for 30 s: {'ok' if not fuzz_failures else 'FAILED'}")
    for text in fuzz_failures:
        print(text)
    failures += len(fuzz_failures)
    failures += _fuzz_inputs(10_000)
    return 1 if failures else 0


def _fuzz_inputs(total: int) -> int:
    """The generated-input fuzzer (shovelsim.qa.fuzz_inputs) over ``total`` documents: 0, or 1 on a failure."""
    from shovelsim.qa import fuzz_inputs
    try:
        fuzz_inputs.main([str(total)])
    except Exception as err:  # hypothesis has printed the falsifying example
        print(f"fuzzing generated inputs: FAILED\n{err}")
        return 1
    print(f"fuzzing generated inputs ({total} documents): ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
