"""Build the C FMUs: ``python -m shovelsim.codegen.build [NAME ...]`` (``make fmus``).

For each model folder ``sources/<Fmu>/`` (``interface.toml``, ``model.h``, ``model.c``) this
stages an FMU tree per FMI version under ``build/<Fmu>/fmi<N>/``::

    modelDescription.xml                 generated from interface.toml
    sources/fmi/...                      the shared glue (fmu_glue.h, fmu_common.c, fmi<N>_api.c)
    sources/lib/...                      the shared numerics the model lists
    sources/model/...                    the model, plus the generated variables.h / variables.c
    sources/buildDescription.xml         (FMI 3)
    resources/...                        the files the model lists
    binaries/<platform>/<Fmu>.<suffix>   compiled here with CMake (sources/CMakeLists.txt: C99,
                                         -Wall -Wextra -Werror with GCC and Clang), platform names fmpy's

and zips it to ``fmus/fmi<N>/<Fmu>.fmu``. The FMI headers come from the installed fmpy.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy

from shovelsim.errors import ShovelsimError
from shovelsim.paths import BUILD, DOCS, FMUS, ROOT, SOURCES, fmu_path  # noqa: F401 (fmu_path: the build's API)
from shovelsim.codegen import fmi_interface


# Every C FMU of the project, in build order.
C_FMUS = ["LoadPinSensor", "LoadPinProcessor", "ShovelPlantRigid", "ShovelDrives", "Operator", "PayloadEstimator"]

# Python FMUs (pythonfmu, FMI 2.0 co-simulation only).
PYTHON_FMUS = ["ShovelPlantExudyn"]

FMI_HEADERS = Path(fmpy.__file__).parent / "c-code"
# binaries/ folder names of this platform (fmpy's), per FMI version; the flags are in sources/CMakeLists.txt
PLATFORM = {2: fmpy.platform, 3: fmpy.platform_tuple}
CMAKE = shutil.which("cmake") or "cmake"


# Further platforms, cross-compiled with Zig's C compiler where it is installed (pip install 'shovelsim[platforms]'):
# the binaries/ folder names in FMI 2 (win64 is the standard's; aarch64 has none there, and tools take FMI 3's) and
# FMI 3, Zig's target (aarch64 against glibc 2.17, as the x86_64 build's symbol versions: fmi/glibc_compat.h), the
# library's suffix.
CROSS_PLATFORMS = {
    "x86_64-windows": {2: "win64", 3: "x86_64-windows", "target": "x86_64-windows-gnu", "suffix": ".dll"},
    "aarch64-linux": {2: "aarch64-linux", 3: "aarch64-linux", "target": "aarch64-linux-gnu.2.17", "suffix": ".so"},
}
# The flags sources/CMakeLists.txt gives GCC and Clang (tests/test_platforms.py compares the two), for Zig's clang
CROSS_FLAGS = ["-O3", "-fno-math-errno", "-Wall", "-Wextra", "-Werror"]


class BuildError(ShovelsimError, RuntimeError):
    pass


def zig_cc() -> list[str] | None:
    """The command of Zig's C compiler (the ziglang package), or None where it is not installed."""
    try:
        import ziglang  # noqa: F401  (only whether it is there)
    except ImportError:
        return None
    return [sys.executable, "-m", "ziglang", "cc"]


def cross_compile(tree: Path, name: str, fmi_version: int, platform: str) -> Path:
    """The staged sources compiled for one of CROSS_PLATFORMS with Zig into the tree's binaries/ folder."""
    iface = fmi_interface.load(SOURCES / name / "interface.toml")
    spec = CROSS_PLATFORMS[platform]
    out = tree / "binaries" / spec[fmi_version] / f"{name}{spec['suffix']}"
    out.parent.mkdir(parents=True, exist_ok=True)
    src = tree / "sources"
    elf = spec["suffix"] == ".so"
    command = [*zig_cc(), "-target", spec["target"], "-std=c99", "-shared", "-s", *CROSS_FLAGS,
               *iface.compiler_options.split(), "-I", str(src), "-I", str(FMI_HEADERS),
               *(str(src / f) for f in _source_files(iface, SOURCES / name, fmi_version)), "-o", str(out)]
    if elf:  # as the ELF build: position-independent, the FMI functions alone exported
        command += ["-fPIC", "-fvisibility=hidden", f"-Wl,--version-script={SOURCES / 'fmi' / 'exports.map'}", "-lm"]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0 or not out.exists():
        raise BuildError(f"cross-compiling {name} (FMI {fmi_version}) for {platform} failed:\n{result.stderr[-4000:]}")
    for stray in out.parent.iterdir():  # the import library Zig writes beside a DLL (named for a source file)
        if stray != out:
            stray.unlink()
    return out


def _source_files(iface: fmi_interface.Interface, model_dir: Path, fmi_version: int) -> list[str]:
    model_c = sorted(p.name for p in model_dir.glob("*.c"))
    return (["fmi/fmu_common.c", f"fmi/fmi{fmi_version}_api.c", "model/variables.c"]
            + [f"model/{c}" for c in model_c] + [f for f in iface.sources if f.endswith(".c")])


def stage(name: str, fmi_version: int, tree: Path | None = None) -> Path:
    """Write the FMU tree of ``name`` for one FMI version into ``tree`` (default build/<name>/fmi<N>/, the shipped
    build's; a variant built elsewhere leaves that one alone); return its folder."""
    model_dir = SOURCES / name
    iface = fmi_interface.load(model_dir / "interface.toml")
    if iface.model_name != name:
        raise BuildError(f"{model_dir / 'interface.toml'}: model_name {iface.model_name!r} differs from folder {name!r}")
    tree = tree if tree is not None else BUILD / name / f"fmi{fmi_version}"
    if tree.exists():
        shutil.rmtree(tree)
    src = tree / "sources"
    (src / "fmi").mkdir(parents=True)
    (src / "model").mkdir()
    for f in ("fmu_defs.h", "fmu_glue.h", "glibc_compat.h", "fmu_common.c", f"fmi{fmi_version}_api.c"):
        shutil.copy2(SOURCES / "fmi" / f, src / "fmi" / f)
    for f in sorted(model_dir.iterdir()):
        if f.suffix in (".c", ".h"):
            shutil.copy2(f, src / "model" / f.name)
    for rel in iface.sources:
        if not rel.startswith("lib/"):
            raise BuildError(f"{model_dir / 'interface.toml'}: [fmu] sources entry {rel!r} must lie in lib/")
        lib_file = SOURCES / rel
        (src / "lib").mkdir(exist_ok=True)
        shutil.copy2(lib_file, src / rel)
        if lib_file.suffix == ".c":  # a .c comes with its header; a header may come alone (tables)
            shutil.copy2(lib_file.with_suffix(".h"), src / Path(rel).with_suffix(".h"))
    (src / "model" / "variables.h").write_text(fmi_interface.c_header(iface))
    (src / "model" / "variables.c").write_text(fmi_interface.c_source(iface, fmi_version))
    files = _source_files(iface, model_dir, fmi_version)
    if fmi_version == 2:
        (tree / "modelDescription.xml").write_text(fmi_interface.fmi2_model_description(iface, files))
    else:
        (tree / "modelDescription.xml").write_text(fmi_interface.fmi3_model_description(iface))
        (src / "buildDescription.xml").write_text(fmi_interface.fmi3_build_description(iface, files))
        if iface.groups:
            (tree / "terminalsAndIcons").mkdir()
            (tree / "terminalsAndIcons" / "terminalsAndIcons.xml").write_text(fmi_interface.fmi3_terminals(iface))
    resources = _resources(model_dir)
    if resources:
        (tree / "resources").mkdir()
        for res in resources:
            shutil.copy2(res, tree / "resources" / res.name)
    return tree


def _resources(model_dir: Path) -> list[Path]:
    """Files a model ships in resources/: listed, one path per line, in its ``resources.txt``."""
    listing = model_dir / "resources.txt"
    if not listing.exists():
        return []
    paths = []
    for line in listing.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            path = (ROOT / line).resolve()
            if not path.exists():
                raise BuildError(f"{listing}: resource {line!r} does not exist (for the calibration table: "
                                 "run 'shovelsim calibrate')")
            paths.append(path)
    return paths


def compile_tree(tree: Path, name: str, fmi_version: int, cc: str | None = None,
                 extra_flags: list[str] | None = None) -> Path:
    """Compile the staged sources into binaries/<platform>/<name><suffix> with CMake (sources/CMakeLists.txt):
    one build folder per FMU, FMI version, compiler and extra flags under build/cmake/, configured once."""
    import hashlib

    iface = fmi_interface.load(SOURCES / name / "interface.toml")
    files = _source_files(iface, SOURCES / name, fmi_version)  # the list the model description carries
    options = iface.compiler_options
    extra = " ".join(extra_flags or [])
    variant = hashlib.sha256(f"{cc}|{extra}".encode()).hexdigest()[:8] if cc or extra else "default"
    folder = BUILD / "cmake" / f"{name}-fmi{fmi_version}-{variant}"
    settings = {"FMU_NAME": name, "FMU_TREE": tree.resolve().as_posix(), "FMU_SOURCES": ";".join(files),
                "FMU_PLATFORM": PLATFORM[fmi_version], "FMU_SUFFIX": fmpy.sharedLibraryExtension,
                "FMI_HEADERS": FMI_HEADERS.as_posix(), "FMU_OPTIONS": options, "FMU_EXTRA": extra}
    configure = [CMAKE, "-S", str(SOURCES), "-B", str(folder), *[f"-D{k}={v}" for k, v in settings.items()]]
    if cc:
        configure.append(f"-DCMAKE_C_COMPILER={cc}")
    if shutil.which(CMAKE) is None:
        raise BuildError("cmake not found: the C FMUs build with CMake 3.16 or later (put it on PATH)")
    for cmd in (configure, [CMAKE, "--build", str(folder), "--config", "Release"]):
        result = subprocess.run(cmd, capture_output=True, text=True)
        if result.returncode != 0:
            raise BuildError(f"compiling {name} (FMI {fmi_version}) failed:\n{result.stdout[-4000:]}{result.stderr}")
    out = binary(tree, name, fmi_version)
    if not out.exists():
        raise BuildError(f"compiling {name} (FMI {fmi_version}): CMake did not write {out}")
    return out


def binary(tree: Path, name: str, fmi_version: int) -> Path:
    """The compiled library of a staged tree."""
    return tree / "binaries" / PLATFORM[fmi_version] / f"{name}{fmpy.sharedLibraryExtension}"


def zip_tree(tree: Path, target: Path) -> Path:
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(tree.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(tree).as_posix())
    os.replace(tmp, target)
    return target


def write_docs(name: str) -> Path:
    iface = fmi_interface.load(SOURCES / name / "interface.toml")
    DOCS.mkdir(parents=True, exist_ok=True)
    path = DOCS / f"{name}.md"
    path.write_text(fmi_interface.markdown(iface))
    return path


def build(name: str, fmi_version: int, platforms: bool = True) -> Path:
    """The FMU of ``name``: this platform's binary (CMake) and, with ``platforms`` where Zig is installed,
    CROSS_PLATFORMS' binaries."""
    tree = stage(name, fmi_version)
    compile_tree(tree, name, fmi_version)
    if platforms and zig_cc() is not None:
        for platform in CROSS_PLATFORMS:
            cross_compile(tree, name, fmi_version, platform)
    return zip_tree(tree, fmu_path(name, fmi_version))


PYTHON_FMU_SCRIPTS = {2: ("pythonfmu", "shovel_plant_exudyn.py"), 3: ("pythonfmu3", "shovel_plant_exudyn_fmi3.py")}


def build_python_fmu(name: str = "ShovelPlantExudyn", fmi_version: int = 2) -> Path:
    """Stage the pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0) script with its resources and build
    fmus/fmi<N>/<name>.fmu; the FMI 3.0 one gets the rigid plant's terminals."""
    import json
    import zipfile
    from shovelsim.plants.exudyn_parameters import exudyn_parameters

    tool, script_name = PYTHON_FMU_SCRIPTS[fmi_version]
    stage_dir = BUILD / name / tool
    if stage_dir.exists():
        shutil.rmtree(stage_dir)
    stage_dir.mkdir(parents=True)
    shutil.copy2(SOURCES / name / script_name, stage_dir / script_name)
    shutil.copy2(SOURCES / name / "plant_fmu.py", stage_dir / "plant_fmu.py")
    shutil.copy2(SOURCES / "shovelsim" / "plants" / "exudyn_plant.py", stage_dir / "exudyn_plant.py")
    shutil.copy2(SOURCES / "shovelsim" / "machine" / "shovel_model_generated.py", stage_dir / "shovel_model_generated.py")
    rigid = fmi_interface.load(SOURCES / "ShovelPlantRigid" / "interface.toml")
    (stage_dir / "plant_interface.json").write_text(json.dumps(
        [{"name": v.name, "causality": v.causality, "type": v.type, "unit": v.unit, "description": v.description,
          "start": v.start, "min": v.min, "max": v.max} for v in rigid.variables], indent=1) + "\n")
    (stage_dir / "tool.json").write_text(json.dumps(
        {"name": fmi_interface.TOOL, "copyright": fmi_interface.COPYRIGHT, "license": fmi_interface.LICENSE,
         "generation_tool": fmi_interface.generation_tool(),
         "annotation": fmi_interface.tool_annotation(rigid.required_inputs(), rigid.groups),
         "annotation_fmi3": fmi_interface.tool_annotation(rigid.required_inputs(), []),  # groups: the terminals
         "default_experiment": {"stopTime": rigid.default_stop, "stepSize": rigid.default_step}}, indent=1) + "\n")
    (stage_dir / "parameters.json").write_text(json.dumps(exudyn_parameters(), indent=1) + "\n")
    (stage_dir / "units.json").write_text(json.dumps(fmi_interface.UNITS, indent=1) + "\n")
    dest = FMUS / f"fmi{fmi_version}"
    dest.mkdir(parents=True, exist_ok=True)
    project = ["plant_fmu.py", "exudyn_plant.py", "shovel_model_generated.py", "plant_interface.json",
               "parameters.json", "units.json", "tool.json"]
    # --handle-state, --serialize-state: the FMU state is PlantCore's (the variables and the plant's own)
    result = subprocess.run([sys.executable, "-m", tool, "build", "-f", script_name, "-d", str(dest),
                             "--handle-state", "--serialize-state", *project],
                            cwd=stage_dir, capture_output=True, text=True)
    built = dest / f"{name}.fmu"
    if result.returncode != 0 or not built.exists():
        raise BuildError(f"building {name} (FMI {fmi_version}.0) with {tool} failed:\n{result.stdout}{result.stderr}")
    if fmi_version == 3:
        with zipfile.ZipFile(built, "a", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("terminalsAndIcons/terminalsAndIcons.xml", fmi_interface.fmi3_terminals(rigid))
    return built


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m shovelsim.codegen.build", description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help=f"FMUs to build (default: all of {', '.join(C_FMUS)})")
    args = parser.parse_args(argv)
    names = args.names or C_FMUS + PYTHON_FMUS
    unknown = [n for n in names if n not in C_FMUS + PYTHON_FMUS]
    if unknown:
        print(f"error: unknown FMU {', '.join(unknown)}; known: {', '.join(C_FMUS + PYTHON_FMUS)}", file=sys.stderr)
        return 2
    python_fmus = [n for n in names if n in PYTHON_FMUS]
    names = [n for n in names if n in C_FMUS]
    jobs = [(n, v) for n in names for v in (2, 3)]
    try:
        with concurrent.futures.ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
            for (n, v), path in zip(jobs, pool.map(lambda job: build(*job), jobs)):
                print(f"built {path.relative_to(ROOT)}")
        for n in names:
            write_docs(n)
        for n in python_fmus:
            for version in PYTHON_FMU_SCRIPTS:
                print(f"built {build_python_fmu(n, version).relative_to(ROOT)}")
    except (BuildError, fmi_interface.InterfaceError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
