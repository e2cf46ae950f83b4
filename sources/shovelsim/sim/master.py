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

from shovelsim.sim.fmu import Fmu, FmuError, is_python_fmu, kind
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

    def by_role(self, role: str, variable: str) -> np.ndarray:
        """The record of a variable of the instance that plays ``role`` (scenario.ROLES)."""
        return self.columns[self.scenario.column(role, variable)]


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
                # a Python FMU passes its errors to the importer only with logging on (Fmu)
                fmus[name] = Fmu(spec.path, parameters=spec.parameters, instance_name=name,
                                 logging=is_python_fmu(spec.path))
            except FmuError as err:
                raise ScenarioError(f"{scenario.path}: fmus.{name}: {err}") from err
        plan = _Plan(scenario, fmus)
        data, step_time = _simulate(scenario, fmus, plan, progress)
    finally:
        for fmu in fmus.values():
            fmu.close()
    time_axis = np.arange(len(data)) * scenario.record_interval
    return Result(scenario, time_axis, {c: data[:, k] for k, c in enumerate(plan.columns)},
                  time.perf_counter() - start_wall, step_time)


class _Plan:
    """The exchange: per source FMU one batched get, per target one batched set (each target input reads
    the value slot of its source output), and the record's batched gets."""

    def __init__(self, scenario: Scenario, fmus: dict[str, Fmu]):
        sources = {n: [c for c in scenario.connections if c.source == n] for n in fmus}
        targets = {n: [c for c in scenario.connections if c.target == n] for n in fmus}
        self.gets = {n: _Batch(fmus[n], [c.output for c in cs]) for n, cs in sources.items() if cs}
        self.sets = {n: _Batch(fmus[n], [c.input for c in cs]) for n, cs in targets.items() if cs}
        order = [(c.source, c.output) for cs in sources.values() for c in cs]
        index_of = {key: k for k, key in enumerate(order)}
        self.slots = {n: [index_of[(c.source, c.output)] for c in cs] for n, cs in targets.items() if cs}
        self.exchanged = [None] * len(order)
        self.records = {n: _Batch(fmus[n], [v for f, v in scenario.record if f == n])
                        for n in fmus if any(f == n for f, _ in scenario.record)}
        self.columns = [f"{f}.{v}" for f, v in scenario.record]
        col_index = {(f, v): k for k, (f, v) in enumerate(scenario.record)}
        self.record_cols = {n: [col_index[(n, v)] for v in b.names] for n, b in self.records.items()}
        self.ratios = {n: scenario.fmus[n].ratio for n in fmus}

    def read_outputs(self, n: int) -> None:
        """The connected outputs at tick n of the FMUs at a communication point of theirs: a slower FMU's
        outputs are held between its points (it reaches them only then), as libcosim and FMU containers
        hand them on."""
        k = 0
        for name, batch in self.gets.items():
            if n % self.ratios[name] == 0:
                buf = [None] * len(batch.names)
                batch.get(buf)
                self.exchanged[k:k + len(buf)] = buf
            k += len(batch.names)

    def set_inputs(self, name: str) -> None:
        if name in self.sets:
            self.sets[name].set([self.exchanged[s] for s in self.slots[name]])

    def record(self, data: np.ndarray, row: int) -> None:
        for n, batch in self.records.items():
            buf = [0.0] * len(batch.names)
            batch.get(buf)
            data[row, self.record_cols[n]] = buf


def _simulate(scenario: Scenario, fmus: dict[str, Fmu], plan: _Plan, progress: bool | None):
    """Step every FMU at its rate to the stop time (Jacobi: inputs from the tick's outputs, then the steps);
    returns the record and the wall time spent in each FMU's doStep."""
    record_ratio = round(scenario.record_interval / scenario.base_step)
    n_steps = int(round(scenario.stop_time / scenario.base_step))
    data = np.zeros((n_steps // record_ratio + 1, len(plan.columns)))
    step_time = {name: 0.0 for name in fmus}
    plan.record(data, 0)
    show = progress if progress is not None else scenario.stop_time > 5.0
    bar = tqdm(total=n_steps, desc=scenario.name, unit="step", disable=not show, leave=False, mininterval=0.5)
    h = scenario.base_step
    for n in range(n_steps):
        t = n * h
        plan.read_outputs(n)
        due = [name for name in fmus if n % plan.ratios[name] == 0]
        for name in due:
            plan.set_inputs(name)
        for name in due:
            started = time.perf_counter()
            try:
                fmus[name].step_from(t, plan.ratios[name] * h)
            except FmuError as err:
                raise ScenarioError(f"{scenario.path}: fmus.{name}: {err}") from err
            step_time[name] += time.perf_counter() - started
        if (n + 1) % record_ratio == 0:
            plan.record(data, (n + 1) // record_ratio)
        if n % 1000 == 0:
            bar.update(min(1000, n_steps - n))
    bar.close()
    return data, step_time
