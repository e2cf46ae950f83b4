"""The co-simulation master: load the scenario's FMUs with fmpy, apply parameters, exchange
outputs to inputs, step each FMU at its own rate, record.

Scheduling: on the base clock t_n = n * base_step, every FMU whose step divides n is due. At each
tick the master reads every connected output (the values at t_n), sets the due FMUs' inputs, then
steps the due FMUs from t_n (a Jacobi scheme: no FMU sees another's output of the same tick).
Inputs of an FMU that is not due keep the value set at its last step (sample and hold).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from shovelsim.sim.fmu import Fmu, FmuError, kind
from shovelsim.sim.scenario import Scenario, ScenarioError


@dataclass
class Result:
    scenario: Scenario
    time: np.ndarray
    columns: dict[str, np.ndarray]  # "fmu.variable" -> values at the record instants
    wall_time: float
    step_time: dict[str, float] | None = None  # wall time [s] in each FMU's doStep

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]


class _Batch:
    """Value references of one FMU grouped by type, for one get or set call per type."""

    def __init__(self, fmu: Fmu, names: list[str]):
        self.fmu = fmu
        self.names = names
        self.groups: dict[str, tuple[list[int], list[int]]] = {}
        for k, name in enumerate(names):
            var = fmu.variable(name)
            vrs, idx = self.groups.setdefault(kind(var), ([], []))
            vrs.append(var.valueReference)
            idx.append(k)

    def get(self, out: list) -> None:
        for type_, (vrs, idx) in self.groups.items():
            for k, value in zip(idx, self.fmu.get_values(type_, vrs)):
                out[k] = value

    def set(self, values: list) -> None:
        for type_, (vrs, idx) in self.groups.items():
            self.fmu.set_values(type_, vrs, [values[k] for k in idx])


def run(scenario: Scenario, progress: bool | None = None) -> Result:
    """Run the scenario to its stop time; FMU failures become ScenarioError naming the FMU."""
    start_wall = time.perf_counter()
    fmus: dict[str, Fmu] = {}
    try:
        for name, spec in scenario.fmus.items():
            try:
                fmus[name] = Fmu(spec.path, parameters=spec.parameters, instance_name=name)
            except FmuError as err:
                raise ScenarioError(f"{scenario.path}: fmus.{name}: {err}") from err
        # Exchange plan: per source FMU one batched get, per target one batched set.
        sources = {n: [c for c in scenario.connections if c.source == n] for n in fmus}
        targets = {n: [c for c in scenario.connections if c.target == n] for n in fmus}
        get_batches = {n: _Batch(fmus[n], [c.output for c in cs]) for n, cs in sources.items() if cs}
        set_batches = {n: _Batch(fmus[n], [c.input for c in cs]) for n, cs in targets.items() if cs}
        # Map each target input to the value slot of its source output.
        order = []
        for n, cs in sources.items():
            for c in cs:
                order.append((c.source, c.output))
        index_of = {key: k for k, key in enumerate(order)}
        target_slots = {n: [index_of[(c.source, c.output)] for c in cs] for n, cs in targets.items() if cs}
        record_batches = {}
        for n in fmus:
            names = [v for f, v in scenario.record if f == n]
            if names:
                record_batches[n] = _Batch(fmus[n], names)
        columns = [f"{f}.{v}" for f, v in scenario.record]
        record_ratio = round(scenario.record_interval / scenario.base_step)
        n_steps = int(round(scenario.stop_time / scenario.base_step))
        n_records = n_steps // record_ratio + 1
        data = np.zeros((n_records, len(columns)))
        col_index = {(f, v): k for k, (f, v) in enumerate(scenario.record)}
        record_cols = {n: [col_index[(n, v)] for v in b.names] for n, b in record_batches.items()}
        ratios = {n: scenario.fmus[n].ratio for n in fmus}
        exchanged = [None] * len(order)
        step_time = {name: 0.0 for name in fmus}

        def record(row: int) -> None:
            for n, batch in record_batches.items():
                buf = [0.0] * len(batch.names)
                batch.get(buf)
                data[row, record_cols[n]] = buf

        record(0)
        show = progress if progress is not None else scenario.stop_time > 5.0
        bar = tqdm(total=n_steps, desc=scenario.name, unit="step", disable=not show, leave=False, mininterval=0.5)
        h = scenario.base_step
        for n in range(n_steps):
            t = n * h
            # 1. the connected outputs at t of the FMUs at a communication point of theirs: a slower FMU's
            # outputs are held between its points (it reaches them only then), as libcosim and FMU
            # containers hand them on
            k = 0
            for name, batch in get_batches.items():
                if n % ratios[name] == 0:
                    buf = [None] * len(batch.names)
                    batch.get(buf)
                    exchanged[k:k + len(buf)] = buf
                k += len(batch.names)
            # 2. inputs of the due FMUs, 3. step them
            for name, fmu in fmus.items():
                if n % ratios[name]:
                    continue
                if name in set_batches:
                    set_batches[name].set([exchanged[s] for s in target_slots[name]])
            for name, fmu in fmus.items():
                if n % ratios[name]:
                    continue
                step = ratios[name] * h
                started = time.perf_counter()
                try:
                    fmu.step_from(t, step)
                except FmuError as err:
                    raise ScenarioError(f"{scenario.path}: fmus.{name}: {err}") from err
                step_time[name] += time.perf_counter() - started
            if (n + 1) % record_ratio == 0:
                record((n + 1) // record_ratio)
            if n % 1000 == 0:
                bar.update(min(1000, n_steps - n))
        bar.close()
    finally:
        for fmu in fmus.values():
            fmu.close()
    time_axis = np.arange(n_records) * scenario.record_interval
    return Result(scenario, time_axis, {c: data[:, k] for k, c in enumerate(columns)},
                  time.perf_counter() - start_wall, step_time)
