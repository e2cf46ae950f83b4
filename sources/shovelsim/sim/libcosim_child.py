"""The libcosim engine's child process: ``python -m shovelsim.sim.libcosim_child JOB.json``.

Runs an SSP export (shovelsim.sim.ssp) in libcosim (libcosimpy, the Open Simulation Platform's co-simulation
engine: its own master algorithm in C++, an independent host of the project's FMUs) to the job's stop time and
records the job's variables every record interval into the job's ``out`` (npz, written whole, then renamed into
place). libcosim has no values before its first step: the record's first instant holds those after the first base
step. A child of its own: a crash in libcosim or an FMU must not take the caller along.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import tempfile
import zipfile


def main(job_file: str) -> int:
    signal.signal(signal.SIGTERM, lambda number, frame: sys.exit(143))
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's (it ends this child with SIGTERM)
    import numpy as np
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    with open(job_file, encoding="utf-8") as f:
        job = json.load(f)
    with tempfile.TemporaryDirectory(prefix="shovelsim-libcosim-") as folder:
        zipfile.ZipFile(job["ssp"]).extractall(folder)
        execution = CosimExecution.from_ssp_file(os.path.join(folder, "SystemStructure.ssd"))
        observer = CosimObserver.create_last_value()
        execution.add_observer(observer)
        slaves = {info.name.decode(): info.index for info in execution.slave_infos()}
        getters = {"Real": observer.last_real_values, "Integer": observer.last_integer_values,
                   "Boolean": observer.last_boolean_values}
        groups = {}  # (slave, type) -> (value references, record columns)
        for column, (instance, variable, type_) in enumerate(job["record"]):
            refs = {v.name.decode(): v.reference for v in execution.slave_variables(slaves[instance])}
            refs_, columns = groups.setdefault((slaves[instance], type_), ([], []))
            refs_.append(refs[variable])
            columns.append(column)
        base = int(round(job["base_step"] * 1e9))
        interval = int(round(job["interval"] * 1e9))
        rows = int(round(job["stop_time"] / job["interval"])) + 1
        record = np.empty((rows, len(job["record"])))
        for k in range(rows):
            if not execution.simulate_until(max(base, k * interval)):
                print(f"libcosim: the step to {k * job['interval']:g} s failed", file=sys.stderr)
                return 1
            for (slave, type_), (refs_, columns) in groups.items():
                record[k, columns] = getters[type_](slave, refs_)
        partial = job["out"] + ".partial.npz"
        np.savez(partial, record=record)
        os.replace(partial, job["out"])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
