"""ShovelPlantExudyn: the Exudyn multibody plant as an FMI 2.0 co-simulation FMU (pythonfmu).

Its inputs and outputs are declared by the rigid plant's interface (plant_interface.json in the
resources, written from sources/ShovelPlantRigid/interface.toml at build time), so names, units and descriptions are
the same by construction. Parameters: the Exudyn-specific ones below, defaults from the machine file
(parameters.json, written at build time). One persistent Exudyn solver is advanced per doStep.
FMU state get/set is not supported (declared so in the model description).
"""

import json
import sys
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, fromstring

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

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


class RealWithUnit(Real):
    """A Real with the unit and the bounds of its declaration (pythonfmu writes neither)."""

    def __init__(self, name, unit=None, min=None, max=None, **kwargs):
        super().__init__(name, **kwargs)
        self.unit, self.min, self.max = unit, min, max

    def to_xml(self):
        parent = super().to_xml()
        real = parent.find("Real")
        if self.unit:
            real.set("unit", self.unit)
        for key, value in (("min", self.min), ("max", self.max)):
            if value is not None:
                real.set(key, repr(float(value)))
        return parent


class ShovelPlantExudyn(Fmi2Slave):
    author = "shovelsim"
    description = ("Exudyn multibody rope shovel with an elastic hoist rope over the boom-point sheave, sheave on its "
                   "joint (the load-pin force), drum and crowd drive inertia, friction, brake; the rigid plant's interface.")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.folder = Path(self.resources) if self.resources else Path(__file__).parent
        if str(self.folder) not in sys.path:
            sys.path.insert(0, str(self.folder))
        self.base = json.loads((self.folder / "parameters.json").read_text())
        self.units = json.loads((self.folder / "units.json").read_text())
        self.tool = json.loads((self.folder / "tool.json").read_text())  # copyright, license, generation tool
        self.copyright, self.license = self.tool["copyright"], self.tool["license"]
        interface = json.loads((self.folder / "plant_interface.json").read_text())
        declared = {item["name"]: item for item in interface}
        self.inputs, self.outputs_list = [], []
        for item in interface:
            name, causality, kind = item["name"], item["causality"], item.get("type", "Real")
            if causality not in ("input", "output"):
                continue
            if causality == "input":
                self.inputs.append(name)
            else:
                self.outputs_list.append(name)
            value = item.get("start")  # outputs have none: they read 0 until initialisation has computed them
            setattr(self, name, (False if kind == "Boolean" else 0.0) if value is None else value)
            caus = Fmi2Causality.input if causality == "input" else Fmi2Causality.output
            if kind == "Boolean":
                self.register_variable(Boolean(name, causality=caus, variability=Fmi2Variability.discrete,
                                               description=item["description"]))
            else:
                self.register_variable(RealWithUnit(name, unit=item.get("unit"), causality=caus,
                                                    description=item["description"]))
        self.bounds = {}  # parameter: (min, max, unit), checked before the solver is built
        for name in PARAMETERS:
            item = OWN_PARAMETERS.get(name) or declared[name]
            self.bounds[name] = (item.get("min"), item.get("max"), item.get("unit") or "")
            setattr(self, name, float(self.base[name]))
            self.register_variable(RealWithUnit(name, unit=item.get("unit"), min=item.get("min"), max=item.get("max"),
                                                causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                                description=item["description"]))
        self.plant = None

    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        cosim = root.find("CoSimulation")
        cosim.set("canGetAndSetFMUstate", "false")  # the Exudyn solver's state is not captured
        cosim.set("canSerializeFMUstate", "false")
        used = {v.unit for v in self.vars.values() if isinstance(v, RealWithUnit) and v.unit}
        definitions = Element("UnitDefinitions")
        for name in sorted(used):
            unit = SubElement(definitions, "Unit", name=name)
            if self.units[name]["base"] is not None:
                SubElement(unit, "BaseUnit", {k: str(e) for k, e in self.units[name]["base"].items()})
            for display, factor in self.units[name]["display"].items():
                SubElement(unit, "DisplayUnit", name=display, factor=repr(factor))
        root.insert(list(root).index(cosim) + 1, definitions)
        root.set("generationTool", self.tool["generation_tool"])
        experiment = self.tool["default_experiment"]  # the rigid plant's
        root.insert(list(root).index(root.find("ModelVariables")),
                    Element("DefaultExperiment", startTime="0.0", stopTime=repr(float(experiment["stopTime"])),
                            stepSize=repr(float(experiment["stepSize"]))))
        vendor = Element("VendorAnnotations")  # required inputs and connector groups, as the rigid plant's
        tool = SubElement(vendor, "Tool", name=self.tool["name"])
        tool.append(fromstring(self.tool["annotation"]))
        root.insert(list(root).index(root.find("ModelVariables")), vendor)
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        if outputs is not None:
            initial = SubElement(structure, "InitialUnknowns")
            for unknown in outputs:
                SubElement(initial, "Unknown", index=unknown.get("index"))
        return root

    def _error(self, message: str):
        """Log at error level (the importer sees why), then fail the call."""
        self.log(message, Fmi2Status.error, "logStatusError")
        raise RuntimeError(message)

    def exit_initialization_mode(self):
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
                self._error(f"fmi2ExitInitializationMode: {name} = {value!r} {unit} {problem}")
        p["payload_start"] = max(0.0, float(self.payload_mass))
        p["hoist_brake_start"] = bool(self.hoist_brake)
        try:
            p.update(exudyn_plant.start_state(p, model))
            self.plant = exudyn_plant.ExudynShovel(p, internal_step=p["internal_step"])
        except Exception as err:  # Exudyn's own reason, at error level rather than only in debug logging
            self._error(f"fmi2ExitInitializationMode: the Exudyn model could not be built: {err}")
        self._inputs_to_plant()
        self._outputs_from_plant()

    def _inputs_to_plant(self):
        self.plant.set_inputs(**{name: getattr(self, name) for name in self.inputs})

    def _outputs_from_plant(self):
        for name, value in self.plant.outputs().items():
            setattr(self, name, value)

    def do_step(self, current_time, step_size):
        self._inputs_to_plant()
        try:
            self.plant.step(step_size)
        except RuntimeError as err:  # fmi2Error (the solver cannot go on), Exudyn's reason in the importer's log
            self._error(f"fmi2DoStep at t = {current_time:.6g} s: {err}")
        self._outputs_from_plant()
        return True
