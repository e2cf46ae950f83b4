"""Drive one FMU (FMI 2.0 or 3.0 co-simulation) by variable name, with fmpy.

    with Fmu("fmus/fmi2/LoadPinSensor.fmu", parameters={"noise_rms": 0.0}) as sensor:
        sensor.set(force_x=2e6, force_y=3e6)
        sensor.step(1e-3)
        vm_x, vm_y = sensor.get("Vm_x", "Vm_y")

Values are SI, as the FMUs declare them. Errors name the FMU and the variable.
"""

from __future__ import annotations

import logging
import logging as logging_module  # the parameter `logging` shadows the module
import shutil
import tempfile
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from shovelsim.errors import ShovelsimError

# Every FMU's log messages, "NAME: [STATUS] text" (shovelsim -v shows them); silent unless a handler is added.
FMU_LOG = logging.getLogger("shovelsim.fmu")
FMU_LOG.addHandler(logging.NullHandler())
LOG_LEVELS = (logging.INFO, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL, logging.INFO)  # by status

def c_host_environment() -> dict | None:
    """What a C host (fmusim, a vendor tool) needs in its environment to load a Python FMU (pythonfmu: the Exudyn
    plant) of this Python: its shared library preloaded, PYTHONHOME and PYTHONPATH (the environment's packages:
    exudyn, numpy). None when this Python has no shared library (built without --enable-shared): no C host can
    load the FMU then. `shovelsim fmu-env FMU` prints it."""
    import os
    import sys
    import sysconfig
    library = Path(sysconfig.get_config_var("LIBDIR") or "") / (sysconfig.get_config_var("LDLIBRARY") or "")
    if not library.is_file() or library.suffix != ".so":
        return None
    return {"LD_PRELOAD": str(library), "PYTHONHOME": sys.base_prefix,
            "PYTHONPATH": os.pathsep.join(dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib")))}


class FmuError(ShovelsimError, RuntimeError):
    pass


def is_python_fmu(fmu_file: Path) -> bool:
    """A Python FMU (pythonfmu, pythonfmu3): its resources name the slave's module."""
    import zipfile
    try:
        with zipfile.ZipFile(fmu_file) as zf:
            return "resources/slavemodule.txt" in zf.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def binary_problem(fmu_file: Path, model_identifier: str, fmi_version: int) -> str | None:
    """Why this machine could not load the FMU's binary, found before loading it (a truncated library crashes
    the loading process with SIGBUS): none for this platform, not a shared library, or shorter than its own
    ELF headers say. None when it looks loadable."""
    import struct
    import sys
    import zipfile

    import fmpy
    folder = fmpy.platform if fmi_version == 2 else fmpy.platform_tuple
    name = f"binaries/{folder}/{model_identifier}{fmpy.sharedLibraryExtension}"
    with zipfile.ZipFile(fmu_file) as zf:
        try:
            info = zf.getinfo(name)
        except KeyError:
            have = sorted({n.split("/")[1] for n in zf.namelist() if n.startswith("binaries/") and n.count("/") >= 2})
            return f"has no binary for this platform ({name}; it has {', '.join(have) or 'none'})"
        if not sys.platform.startswith("linux"):
            return None
        with zf.open(info) as f:
            head = f.read(64)
    if len(head) < 64 or head[:4] != b"\x7fELF":
        return f"{name} is not a shared library (no ELF header)"
    order = "<" if head[5] == 1 else ">"
    if head[4] == 2:  # 64-bit
        (table,), (entry, count) = struct.unpack_from(order + "Q", head, 0x28), struct.unpack_from(order + "HH", head, 0x3A)
    else:
        (table,), (entry, count) = struct.unpack_from(order + "I", head, 0x20), struct.unpack_from(order + "HH", head, 0x2E)
    end = table + entry * count
    if info.file_size < end:
        return f"{name} is truncated: {info.file_size} bytes, its headers need {end}"
    return None


def kind(var) -> str:
    """A variable's type by its FMI 2 name (FMI 3's Float64 is Real, Int32 Integer): the one place the two
    versions' type names meet."""
    return {"Float64": "Real", "Int32": "Integer"}.get(var.type, var.type)


def _fmi2_callbacks(record):
    """FMI 2 callbacks whose logger records into this package (fmpy formats the varargs)."""
    from ctypes import byref
    from fmpy.fmi2 import (calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(record)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    try:
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(byref(callbacks))
    except ImportError:
        pass
    return callbacks


class Fmu:
    """One instance of a co-simulation FMU, set up to the start of step mode. logging: instantiate with
    logging on and errors and warnings asked for (off by default: the C FMUs log those anyway; a pythonfmu FMU
    logs nothing with logging off; with it on for every FMU, one Exudyn run ended in a heap corruption at exit,
    not reproduced)."""

    def __init__(self, path: str | Path, parameters: dict | None = None, start_time: float = 0.0,
                 instance_name: str | None = None, logger=None, unzipdir: str | Path | None = None,
                 logging: bool = False):
        self.path = Path(path)
        if not self.path.exists():
            raise FmuError(f"{self.path}: no such FMU (run 'make fmus')")
        self.model_description = read_model_description(str(self.path))
        md = self.model_description
        self.name = instance_name or md.coSimulation.modelIdentifier
        self._owns_dir = unzipdir is None
        self.unzipdir = str(unzipdir) if unzipdir else extract(str(self.path), tempfile.mkdtemp(prefix="shovelsim-"))
        self.variables = {v.name: v for v in md.modelVariables}
        self.fmi_version = int(md.fmiVersion[0])
        self.log: list[str] = []
        cls = FMU2Slave if self.fmi_version == 2 else FMU3Slave
        self.slave = cls(guid=md.guid, unzipDirectory=self.unzipdir,
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName=self.name)
        self.time = start_time
        self._logger = logger
        verbose = FMU_LOG.isEnabledFor(logging_module.INFO)  # shovelsim -v: every FMU, every category
        try:
            if self.fmi_version == 2:
                self._callbacks = _fmi2_callbacks(self._record)
                self.slave.instantiate(loggingOn=logging or verbose, callbacks=self._callbacks)
            else:
                self.slave.instantiate(loggingOn=logging or verbose, logMessage=self._record_fmi3)
            if verbose:
                self.slave.setDebugLogging(True, [])
            elif logging:  # errors and warnings only (a pythonfmu FMU logs nothing at all with logging off)
                wanted = [c.name for c in md.logCategories if c.name in ("logStatusError", "logStatusWarning")]
                if wanted:
                    self.slave.setDebugLogging(True, wanted)
        except Exception as err:
            raise FmuError(f"{self.path.name}: instantiation failed: {err}{self.log_tail()}") from err
        try:
            if self.fmi_version == 2:
                self.slave.setupExperiment(startTime=start_time)
                self.set(**(parameters or {}))
                self.slave.enterInitializationMode()
            else:
                self.set(**(parameters or {}))
                self.slave.enterInitializationMode(startTime=start_time)
            self.slave.exitInitializationMode()
        except Exception as err:
            self.close()
            raise FmuError(f"{self.path.name}: initialization failed: {err}{self.log_tail()}") from err

    # -- the FMU's log -------------------------------------------------------------------------
    _LABELS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]

    def _record(self, env, instance_name, status, category, message):
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self.log.append(f"[{self._LABELS[status] if 0 <= status < 6 else status}] {text}")
        FMU_LOG.log(LOG_LEVELS[status] if 0 <= status < 6 else logging.ERROR, "%s: %s", self.name, self.log[-1])
        if self._logger:
            self._logger(self.name, status, text)

    def _record_fmi3(self, env, status, category, message):
        self._record(env, None, status, category, message)

    def log_tail(self) -> str:
        errors = [m for m in self.log if not m.startswith("[OK]")]
        return (": " + " | ".join(errors[-3:])) if errors else ""

    # -- access by name ----------------------------------------------------------------------
    def variable(self, name: str):
        try:
            return self.variables[name]
        except KeyError as err:
            raise FmuError(f"{self.path.name} has no variable {name!r}") from err

    # -- typed access, the one FMI 2 / FMI 3 switch ---------------------------------------------------
    def get_values(self, type_: str, vrs: list[int], n_values: int | None = None) -> list:
        """Values of one type ("Real", "Integer", "Boolean", "String") by value reference."""
        s, v2 = self.slave, self.fmi_version == 2
        if type_ == "Real":
            if n_values is not None:
                return list(s.getFloat64(vrs, nValues=n_values))
            return list(s.getReal(vrs) if v2 else s.getFloat64(vrs))
        if type_ == "Integer":
            return list(s.getInteger(vrs) if v2 else s.getInt32(vrs))
        if type_ == "Boolean":
            return [bool(b) for b in s.getBoolean(vrs)]
        return list(s.getString(vrs))

    def set_values(self, type_: str, vrs: list[int], values: list) -> None:
        """Set values of one type by value reference."""
        s, v2 = self.slave, self.fmi_version == 2
        if type_ == "Real":
            values = [float(v) for v in values]
            s.setReal(vrs, values) if v2 else s.setFloat64(vrs, values)
        elif type_ == "Integer":
            values = [int(v) for v in values]
            s.setInteger(vrs, values) if v2 else s.setInt32(vrs, values)
        elif type_ == "Boolean":
            s.setBoolean(vrs, [bool(v) for v in values])
        elif type_ == "String":
            s.setString(vrs, [str(v) for v in values])
        else:
            raise FmuError(f"{self.path.name}: type {type_}, which shovelsim does not set")

    # -- access by name ----------------------------------------------------------------------
    def set(self, **values) -> None:
        """Set variables by name; Real/Float64, Integer/Int32, Boolean and String are handled."""
        for name, value in values.items():
            var = self.variable(name)
            try:
                self.set_values(kind(var), [var.valueReference], [value])
            except FmuError:
                raise
            except Exception as err:
                raise FmuError(f"{self.path.name}: setting {name} = {value!r} failed{self.log_tail()}") from err

    def get(self, *names: str):
        """Values by name: one value for one name, a tuple for several; an FMI 3 array gives a list."""
        out = []
        for name in names:
            var = self.variable(name)
            size = 1
            for dim in getattr(var, "dimensions", None) or []:
                size *= int(dim.start)
            if size > 1:
                out.append(self.get_values(kind(var), [var.valueReference], n_values=size))
            else:
                out.append(self.get_values(kind(var), [var.valueReference])[0])
        return out[0] if len(out) == 1 else tuple(out)

    def step(self, h: float) -> None:
        """Advance from the current time by h [s]."""
        self.step_from(self.time, h)

    def step_from(self, t: float, h: float) -> None:
        """doStep from communication point t [s] by h [s]; a failure is an FmuError with the FMU's log."""
        try:
            self.slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except Exception as err:
            raise FmuError(f"{self.path.name}: doStep at t = {t:.6g} s failed: {err}{self.log_tail()}") from err
        self.time = t + h

    # -- lifecycle -----------------------------------------------------------------------------
    def close(self) -> None:
        if self.slave is not None:
            try:
                self.slave.terminate()
            except Exception:
                pass
            try:
                self.slave.freeInstance()
            except Exception:
                pass
            self.slave = None
        if self._owns_dir:
            shutil.rmtree(self.unzipdir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
