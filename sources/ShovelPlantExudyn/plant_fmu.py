"""What the Exudyn plant's FMUs share, FMI 2.0 (pythonfmu) and FMI 3.0 (pythonfmu3): the interface read from the
resources, the parameters' checks, the plant's construction and its step, and the model description's parts that
both versions write alike (units, the vendor annotation).

Its inputs and outputs are declared by the rigid plant's interface (plant_interface.json in the resources, written
from sources/ShovelPlantRigid/interface.toml at build time), so names, units and descriptions are the same by
construction. Parameters: the Exudyn-specific ones below, defaults from the machine file (parameters.json, written
at build time). One persistent Exudyn solver is advanced per doStep. The FMU state (get, set, serialize) is the
variables' values and the plant's state (exudyn_plant.ExudynShovel.get_state: Exudyn's system state with its
accelerations, which is all the trapezoidal integrator carries, and where the Newton matrix in use was built, which
a restore rebuilds), so a restored run continues as the saved one did.
"""

import json
import math
import sys
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, fromstring

# Exudyn plant parameters the FMU exposes (the rest are fixed at build time from the machine file):
# the rigid plant's declaration where it has one (unit, bounds, description), else given here.
PARAMETERS = ["rope_stiffness", "rope_damping_ratio", "dipper_mass", "theta1_start", "theta2_start", "d3_start",
              "swing_coulomb", "swing_viscous", "crowd_coulomb", "crowd_viscous", "hoist_coulomb",
              "hoist_viscous", "brake_torque", "brake_lock_speed", "internal_step"]
OWN_PARAMETERS = {
    "rope_stiffness": {"unit": "N", "min": 1.0, "description": "Axial stiffness EA of the hoist ropes together"},
    "rope_damping_ratio": {"unit": "1", "min": 0.0, "max": 10.0,
                           "description": "Damping ratio of the rope bounce mode (assumed, no source)"},
    "internal_step": {"unit": "s", "min": 1e-6, "max": 0.01, "description": "Exudyn time step inside doStep"},
}
# Exudyn steps one doStep may take (about 2 s of work): a longer communication step is an error, not a hang.
MAX_STEPS_PER_DOSTEP = 20000
DESCRIPTION = ("Exudyn multibody rope shovel (a kinematic tree) with an elastic hoist rope over the boom-point sheave "
               "(the load-pin force: what holds the sheave against its rope legs), drum and crowd drive inertia, "
               "friction, brake; the rigid plant's interface.")


class PlantCore:
    """Mixed into a pythonfmu or pythonfmu3 slave (first among its bases, so that its lifecycle methods are the
    ones called), which supplies declare(name, kind, causality, item) for the variables, ``fmi`` ("fmi2",
    "fmi3": the API's prefix, for the messages) and ``error_status`` (its error status)."""

    def report(self, message: str):
        """Log at error level, and say it on standard error too: pythonfmu's FMI 2.0 wrapper passes nothing to the
        importer's logger while logging is off, and a refused call must say why somewhere."""
        self.log(message, self.error_status, "logStatusError")
        print(f"{self.fmi} ShovelPlantExudyn: {message}", file=sys.stderr, flush=True)

    def fail(self, message: str):
        """Report at error level (the importer sees why), then fail the call."""
        self.report(message)
        raise RuntimeError(message)

    PLANT_STATE = "_plant_state"  # the FMU state's entries for the plant and the time (not variables' names)
    TIME_STATE = "_time_state"

    def _attributes(self, kind) -> tuple:
        """(readable, writable): value reference -> attribute, the variables of type ``kind``, which pythonfmu's
        getters and setters read and write. Looked up once: pythonfmu resolves each variable's getter or setter
        on every call, and the importer gets and sets every step (an FMU container one variable a call: each
        call's Python is on the plant's critical path)."""
        typed = [(vr, var) for vr, var in self.vars.items() if isinstance(var, kind)]
        tables = self._attribute_cache[kind] = (
            {vr: var.local_name for vr, var in typed if var.getter is not None},
            {vr: var.local_name for vr, var in typed if var.setter is not None})
        return tables

    def get_values(self, kind, vrs) -> list:
        """The values of variables of type ``kind`` (pythonfmu's get_real and the like, faster): the variables are
        the instance's own attributes (setup declares them so), each already of its type (pythonfmu converts)."""
        tables, values = self._attribute_cache, self.__dict__
        readable = tables[kind][0] if kind in tables else self._attributes(kind)[0]
        try:
            return [values[readable[vr]] for vr in vrs]
        except KeyError as err:
            raise TypeError(f"Variable with valueReference={err.args[0]} is not of type {kind.__name__}!") from None

    def set_values(self, kind, vrs, values) -> None:
        """Set variables of type ``kind`` (pythonfmu's set_real and the like, faster)."""
        tables, attributes = self._attribute_cache, self.__dict__
        writable = tables[kind][1] if kind in tables else self._attributes(kind)[1]
        for vr, value in zip(vrs, values):
            if vr not in writable:
                raise TypeError(f"Variable with valueReference={vr} is not of type {kind.__name__} or cannot be set!")
            attributes[writable[vr]] = value

    def _get_fmu_state(self):
        """The FMU state: the variables (pythonfmu's part) and the plant's, as JSON-exact numbers and lists."""
        state = super()._get_fmu_state()
        state[self.PLANT_STATE] = self.plant.get_state() if self.plant is not None else None
        state[self.TIME_STATE] = getattr(self, "now", 0.0)
        return state

    def _set_fmu_state(self, state):
        state = dict(state)
        plant = state.pop(self.PLANT_STATE, None)
        self.now = float(state.pop(self.TIME_STATE, 0.0))
        super()._set_fmu_state(state)
        if plant is None:
            self.plant = None  # saved before initialisation: as then
            return
        if self.plant is None:  # restored into an instance not yet initialised: its plant from the parameters
            self.build_plant(f"{self.fmi}SetFMUstate")
        self.plant.set_state(plant)
        self.__dict__.update(self.plant.outputs())  # the saved instance's outputs, not the rebuilt plant's start

    def exit_initialization_mode(self):
        self.build_plant(f"{self.fmi}ExitInitializationMode")

    def setup_experiment(self, start_time, *args):
        self.now = float(start_time)  # [s] the FMU's time: a doStep must start from it
        return super().setup_experiment(start_time, *args)

    def do_step(self, current_time, step_size):
        """One communication step; False (the importer's error status, the reason logged) for a step the FMU
        cannot take: not finite or not positive, not from the FMU's time, longer than MAX_STEPS_PER_DOSTEP, or one
        the solver fails on (a raised exception would lose the logged reason: pythonfmu reports it as fatal)."""
        call = f"{self.fmi}DoStep"
        now = getattr(self, "now", 0.0)
        problem = None
        if not (math.isfinite(current_time) and math.isfinite(step_size) and step_size > 0.0):
            problem = (f"communication point {current_time!r} and step size {step_size!r} must be finite, the step "
                       "size positive")
        elif abs(current_time - now) > 1e-9 * max(1.0, abs(now)):
            problem = f"communication point {current_time!r} differs from the FMU's time {now!r}"
        elif step_size / float(self.internal_step) > MAX_STEPS_PER_DOSTEP:
            problem = (f"a step of {step_size:g} s is {step_size / float(self.internal_step):.3g} Exudyn steps of "
                       f"{self.internal_step:g} s, more than the {MAX_STEPS_PER_DOSTEP:g} one doStep takes: take "
                       "shorter communication steps")
        if problem is None:
            problem = self.exchange(call, current_time, step_size)
        if problem is not None:
            self.report(f"{call}: {problem}")
            return False
        self.now = self.time = current_time + step_size  # self.time: FMI 3.0's independent variable
        return True

    def setup(self, resources):
        """Read the resources and declare the variables: the rigid plant's inputs and outputs, then PARAMETERS."""
        self._attribute_cache = {}
        self.folder = Path(resources) if resources else Path(__file__).parent
        if str(self.folder) not in sys.path:
            sys.path.insert(0, str(self.folder))
        self.base = json.loads((self.folder / "parameters.json").read_text())
        self.unit_table = json.loads((self.folder / "units.json").read_text())
        self.tool = json.loads((self.folder / "tool.json").read_text())  # copyright, license, generation tool
        interface = json.loads((self.folder / "plant_interface.json").read_text())
        declared = {item["name"]: item for item in interface}
        self.inputs, self.outputs_list = [], []
        for item in interface:
            name, causality, kind = item["name"], item["causality"], item.get("type", "Real")
            if causality not in ("input", "output"):
                continue
            (self.inputs if causality == "input" else self.outputs_list).append(name)
            value = item.get("start")  # outputs have none: they read 0 until initialisation has computed them
            setattr(self, name, (False if kind == "Boolean" else 0.0) if value is None else value)
            self.declare(name, kind, causality, item)
        self.bounds = {}  # parameter: (min, max, unit), checked before the solver is built
        for name in PARAMETERS:
            item = OWN_PARAMETERS.get(name) or declared[name]
            self.bounds[name] = (item.get("min"), item.get("max"), item.get("unit") or "")
            setattr(self, name, float(self.base[name]))
            self.declare(name, "Real", "parameter", item)
        self.plant = None

    def build_plant(self, call: str):
        """Check the parameters and build the Exudyn model (call: the FMI function, for the messages)."""
        import exudyn_plant
        import shovel_model_generated as model

        p = dict(self.base)
        p.update({name: float(getattr(self, name)) for name in PARAMETERS})
        for name, (low, high, unit) in self.bounds.items():
            value, problem = p[name], None
            if value != value or value in (float("inf"), float("-inf")):
                problem = "is not a finite number"
            elif low is not None and value < low:
                problem = f"is below its minimum {low!r} {unit}"
            elif high is not None and value > high:
                problem = f"is above its maximum {high!r} {unit}"
            if problem:
                self.fail(f"{call}: {name} = {value!r} {unit} {problem}")
        p["payload_start"] = max(0.0, float(self.payload_mass))
        p["hoist_brake_start"] = bool(self.hoist_brake)
        try:
            p.update(exudyn_plant.start_state(p, model))
            self.plant = exudyn_plant.ExudynShovel(p, internal_step=p["internal_step"])
        except Exception as err:  # Exudyn's own reason, at error level rather than only in debug logging
            self.fail(f"{call}: the Exudyn model could not be built: {err}")
        problem = self.exchange()
        if problem is not None:
            self.fail(f"{call}: {problem}")

    def exchange(self, call: str = "", current_time: float = 0.0, step_size: float = 0.0) -> str | None:
        """Inputs to the plant, a communication step of step_size [s] unless 0, its outputs back (call: the FMI
        function, for the message). Returns why it failed (the solver cannot go on, an output is not finite), or
        None; the outputs are then those before the step."""
        values = self.__dict__  # the variables are the instance's own attributes (setup declares them so)
        self.plant.set_inputs(**{name: values[name] for name in self.inputs})
        if step_size > 0.0:
            try:
                self.plant.step(step_size)
            except Exception as err:  # Exudyn's own reason
                return (f"at t = {current_time:.6g} s the Exudyn solver failed: "
                        f"{str(err).strip() or type(err).__name__}")
        outputs = self.plant.outputs()
        bad = [name for name, value in outputs.items() if isinstance(value, float) and not math.isfinite(value)]
        if bad:  # an input or parameter beyond what the model can take must not come back as NaN with OK
            return (f"at t = {current_time + step_size:.6g} s output {bad[0]} is {outputs[bad[0]]!r}: an input or "
                    "parameter beyond what the model can take")
        values.update(outputs)
        return None

    def unit_definitions(self, used) -> Element:
        """<UnitDefinitions> of the units used (the same element in FMI 2.0 and 3.0)."""
        definitions = Element("UnitDefinitions")
        for name in sorted(used):
            unit = SubElement(definitions, "Unit", name=name)
            if self.unit_table[name]["base"] is not None:
                SubElement(unit, "BaseUnit", {k: str(e) for k, e in self.unit_table[name]["base"].items()})
            for display, factor in self.unit_table[name]["display"].items():
                SubElement(unit, "DisplayUnit", name=display, factor=repr(factor))
        return definitions

    def vendor_annotations(self) -> Element:
        """Required inputs and connector groups, as the rigid plant's."""
        vendor = Element("VendorAnnotations")
        tool = SubElement(vendor, "Tool", name=self.tool["name"])
        tool.append(fromstring(self.tool["annotation"]))
        return vendor

    def default_experiment_element(self) -> Element:
        experiment = self.tool["default_experiment"]  # the rigid plant's
        return Element("DefaultExperiment", startTime="0.0", stopTime=repr(float(experiment["stopTime"])),
                       stepSize=repr(float(experiment["stepSize"])))
