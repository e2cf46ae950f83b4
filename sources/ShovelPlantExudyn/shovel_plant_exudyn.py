"""ShovelPlantExudyn: the Exudyn multibody plant as an FMI 2.0 co-simulation FMU (pythonfmu).

What the FMI 2.0 and 3.0 FMUs share (the interface, the checks, the step) is plant_fmu.PlantCore; this module
declares the variables and writes the model description the FMI 2.0 way.
"""

from xml.etree.ElementTree import SubElement

from plant_fmu import DESCRIPTION, PlantCore
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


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


CAUSALITY = {"input": Fmi2Causality.input, "output": Fmi2Causality.output, "parameter": Fmi2Causality.parameter}


class ShovelPlantExudyn(PlantCore, Fmi2Slave):
    author = "shovelsim"
    description = DESCRIPTION
    fmi, error_status = "fmi2", Fmi2Status.error

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.setup(self.resources)
        self.copyright, self.license = self.tool["copyright"], self.tool["license"]

    def get_real(self, vrs):
        return self.get_values(Real, vrs)

    def set_real(self, vrs, values):
        self.set_values(Real, vrs, values)

    def declare(self, name, kind, causality, item):
        if kind == "Boolean":
            self.register_variable(Boolean(name, causality=CAUSALITY[causality], variability=Fmi2Variability.discrete,
                                           description=item["description"]))
        elif causality == "parameter":
            self.register_variable(RealWithUnit(name, unit=item.get("unit"), min=item.get("min"), max=item.get("max"),
                                                causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                                description=item["description"]))
        else:
            self.register_variable(RealWithUnit(name, unit=item.get("unit"), causality=CAUSALITY[causality],
                                                description=item["description"]))

    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        cosim = root.find("CoSimulation")
        used = {v.unit for v in self.vars.values() if isinstance(v, RealWithUnit) and v.unit}
        root.insert(list(root).index(cosim) + 1, self.unit_definitions(used))
        root.set("generationTool", self.tool["generation_tool"])
        variables = list(root).index(root.find("ModelVariables"))
        root.insert(variables, self.default_experiment_element())
        root.insert(variables + 1, self.vendor_annotations())
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        if outputs is not None:
            initial = SubElement(structure, "InitialUnknowns")
            for unknown in outputs:
                SubElement(initial, "Unknown", index=unknown.get("index"))
        return root
