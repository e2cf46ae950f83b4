"""The C FMUs on the platforms OEMs' tools run on: every FMU ships x86_64 Linux (loading on glibc 2.17 and later),
x86_64 Windows and aarch64 Linux binaries; the project's plain C host (tests/robust/fmu_run.c) built for each steps
the same FMUs under Wine and QEMU, and each platform's outputs agree with the native build's."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

from shovelsim.codegen import build

HOST = Path(__file__).parent / "robust" / "fmu_run.c"
GLIBC_OLDEST = (2, 17)  # RHEL 7; Ubuntu 20.04 has 2.31


def _binaries(fmu: Path) -> set[str]:
    with zipfile.ZipFile(fmu) as z:
        return {n for n in z.namelist() if n.startswith("binaries/") and not n.endswith("/")}


@pytest.mark.parametrize("version", [2, 3])
def test_every_c_fmu_ships_linux_windows_and_aarch64_binaries(version):
    for name in build.C_FMUS:
        names = _binaries(build.fmu_path(name, version))
        expected = {f"binaries/{build.PLATFORM[version]}/{name}.so"} | {
            f"binaries/{spec[version]}/{name}{spec['suffix']}" for spec in build.CROSS_PLATFORMS.values()}
        assert names == expected, name


def _glibc_needs(library: Path) -> set[tuple[int, ...]]:
    text = subprocess.run(["objdump", "-T", str(library)], capture_output=True, text=True, check=True).stdout
    return {tuple(int(x) for x in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", text)}


def _extract(fmu: Path, folder: Path) -> Path:
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    return folder


@pytest.mark.skipif(shutil.which("objdump") is None, reason="needs objdump (binutils)")
@pytest.mark.parametrize("platform", ["linux64", "aarch64-linux"])
def test_linux_binaries_need_nothing_newer_than_glibc_2_17(tmp_path, platform):
    """Each ELF binary's symbol version needs (objdump -T): the newest at most GLIBC_2.17 (fmi/glibc_compat.h pins
    hypot, exp, log, log2, pow and memcpy to their first versions on x86_64; Zig links aarch64 against 2.17)."""
    for name in build.C_FMUS:
        tree = _extract(build.fmu_path(name, 2), tmp_path / name)
        needs = _glibc_needs(tree / "binaries" / platform / f"{name}.so")
        assert needs and max(needs) <= GLIBC_OLDEST, (name, sorted(needs))


@pytest.mark.skipif(shutil.which("objdump") is None, reason="needs objdump (binutils)")
def test_windows_dlls_export_the_fmi_functions_and_need_only_the_system_runtime(tmp_path):
    for name in build.C_FMUS:
        dll = _extract(build.fmu_path(name, 2), tmp_path / name) / "binaries" / "win64" / f"{name}.dll"
        text = subprocess.run(["objdump", "-p", str(dll)], capture_output=True, text=True, check=True).stdout
        names = text.split("[Ordinal/Name Pointer] Table", 1)[1].split("\n\n", 1)[0]
        exported = set(re.findall(r"\]\s+(\w+)", names))
        assert {"fmi2Instantiate", "fmi2DoStep", "fmi2GetReal", "fmi2FreeInstance"} <= exported, name
        assert all(s.startswith("fmi2") for s in exported), (name, exported)  # nothing else
        imports = set(re.findall(r"DLL Name: (\S+)", text))
        assert imports and all(i == "KERNEL32.dll" or i.startswith("api-ms-win-crt-") for i in imports), imports


def _host(target: str, out: Path) -> Path:
    """The C host built with Zig for ``target``."""
    command = [sys.executable, "-m", "ziglang", "cc", "-target", target, "-std=c99", "-O2", "-Wall", "-Wextra",
               "-Werror", "-I", str(build.FMI_HEADERS), str(HOST), "-o", str(out)]
    subprocess.run(command + ([] if "windows" in target else ["-ldl"]), check=True, capture_output=True)
    return out


# platform: Zig's target for the host, how to run it, how the host names a path
RUNNERS = {
    "linux64": ("x86_64-linux-gnu.2.17", [], lambda p: str(p), "file://{}"),
    "aarch64-linux": ("aarch64-linux-gnu.2.17", ["qemu-aarch64-static", "-L", "/usr/aarch64-linux-gnu"],
                      lambda p: str(p), "file://{}"),
    "win64": ("x86_64-windows-gnu", ["wine"], lambda p: "Z:" + str(p).replace("/", "\\"), "file:///Z:{}"),
}
# what each FMU is stepped with (inputs held) and what is compared
CASES = {
    "ShovelPlantRigid": ({"swing_torque": 30000.0, "crowd_torque": 1500.0},
                         ["theta1", "theta2", "d3", "rope_tension", "theta1_dot", "d3_dot"]),
    # its calibration table read from the resources (a file URI on each platform); the loops' voltages held
    "LoadPinProcessor": ({"Vm_x": 3.2, "Vm_y": 1.9},
                         ["rope_tension", "rope_tension_filtered", "rope_angle_filtered"]),
}


def _available(platform: str) -> bool:
    runner = RUNNERS[platform][1]
    return not runner or shutil.which(runner[0]) is not None and (
        platform != "aarch64-linux" or Path("/usr/aarch64-linux-gnu/lib/ld-linux-aarch64.so.1").exists())


@pytest.mark.skipif(build.zig_cc() is None, reason="needs Zig (pip install 'shovelsim[platforms]')")
@pytest.mark.parametrize("name", sorted(CASES))
def test_each_platforms_binary_steps_like_the_native_one(tmp_path, name):
    """Each platform's binary of the FMU in the C host built for that platform (aarch64 under QEMU, Windows under
    Wine): 3 s of 1 ms steps, the outputs at the end within 1e-9 of the native build's (other compilers and libms:
    not the same bits, the same numbers)."""
    missing = [p for p in RUNNERS if not _available(p)]
    if missing:
        pytest.skip(f"needs {', '.join(RUNNERS[p][1][0] for p in missing)} (.ci/run installs them)")
    tree = _extract(build.fmu_path(name, 2), tmp_path / "fmu")
    md = fmpy.read_model_description(str(tree / "modelDescription.xml"))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs, outputs = CASES[name]
    arguments = [*(f"r{vr[k]}={v!r}" for k, v in inputs.items()), *(f"o{vr[k]}" for k in outputs)]
    finals = {}
    for platform, (target, runner, path, uri) in RUNNERS.items():
        host = _host(target, tmp_path / f"host-{platform}{'.exe' if 'windows' in target else ''}")
        suffix = ".dll" if platform == "win64" else ".so"
        library = tree / "binaries" / platform / f"{name}{suffix}"
        done = subprocess.run([*runner, str(host), path(library), md.guid, uri.format(tree / "resources"), "3.0",
                               "0.001", *arguments], capture_output=True, text=True, timeout=300,
                              env={**os.environ, "WINEDEBUG": "-all", "WINEPREFIX": str(tmp_path / "wine")})
        assert done.returncode == 0, (platform, done.stderr[-2000:])
        finals[platform] = np.array([float(line.split("=")[1]) for line in done.stdout.split()])
    native = finals["linux64"]
    assert len(native) == len(outputs) and np.all(native != 0.0)  # every output away from its start
    for platform, values in finals.items():
        assert np.allclose(values, native, rtol=1e-9, atol=0.0), (platform, values - native)


def test_the_cross_builds_take_the_cmake_builds_flags():
    """build.CROSS_FLAGS are the flags sources/CMakeLists.txt gives GCC and Clang (one list in each build system)."""
    text = (build.SOURCES / "CMakeLists.txt").read_text()
    flags = re.search(r"target_compile_options\(fmu PRIVATE (-O3[^$]*)\$\{options\}", text).group(1).split()
    assert flags == build.CROSS_FLAGS
