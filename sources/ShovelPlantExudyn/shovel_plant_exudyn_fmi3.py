"""ShovelPlantExudyn: the Exudyn multibody plant as an FMI 3.0 co-simulation FMU (pythonfmu3).

The same plant and interface as the FMI 2.0 FMU (plant_fmu.PlantCore), declared the FMI 3.0 way: Float64 and
Boolean variables, the independent variable time, the shovelsim annotation under <Annotations>, the rigid plant's
terminals (terminalsAndIcons.xml, added by the build).
"""

from plant_fmu import DESCRIPTION, PlantCore
from pythonfmu3 import Boolean, Fmi3Causality, Fmi3Slave, Fmi3Status, Fmi3Variability, Float64
from xml.etree.ElementTree import Element, SubElement, fromstring

CAUSALITY = {"input": Fmi3Causality.input, "output": Fmi3Causality.output, "parameter": Fmi3Causality.parameter}


class Float64WithBounds(Float64):
    """A Float64 with the bounds of its declaration (pythonfmu3 writes the unit, not the bounds)."""

    def __init__(self, name, min=None, max=None, **kwargs):
        super().__init__(name, **kwargs)
        self.min, self.max = min, max

    def to_xml(self):
        element = super().to_xml()
        for key, value in (("min", self.min), ("max", self.max)):
            if value is not None:
                element.set(key, repr(float(value)))
        return element


class ShovelPlantExudyn(PlantCore, Fmi3Slave):
    fmi, error_status = "fmi3", Fmi3Status.error

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.author, self.description = "shovelsim", DESCRIPTION
        self.time = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous, description="Simulation time"))
        self.setup(self.resources)
        self.copyright, self.license = self.tool["copyright"], self.tool["license"]

    def get_float64(self, vrs):
        return self.get_values(Float64, vrs)  # (every Float64 here is a scalar)

    def set_float64(self, vrs, values):
        self.set_values(Float64, vrs, values)

    def declare(self, name, kind, causality, item):
        if kind == "Boolean":
            self.register_variable(Boolean(name, causality=CAUSALITY[causality], variability=Fmi3Variability.discrete,
                                           description=item["description"]))
        else:
            parameter = causality == "parameter"
            self.register_variable(Float64WithBounds(
                name, unit=item.get("unit"), min=item.get("min") if parameter else None,
                max=item.get("max") if parameter else None, causality=CAUSALITY[causality],
                variability=Fmi3Variability.fixed if parameter else Fmi3Variability.continuous,
                description=item["description"]))

    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        cosim = root.find("CoSimulation")
        cosim.set("canHandleVariableCommunicationStepSize", "true")
        used = {v.unit for v in self.vars.values() if isinstance(v, Float64) and v.unit}
        root.insert(list(root).index(cosim) + 1, self.unit_definitions(used))
        root.set("generationTool", self.tool["generation_tool"])
        root.set("variableNamingConvention", "flat")  # the rigid plant's names
        root.insert(list(root).index(root.find("ModelVariables")), self.default_experiment_element())
        annotations = SubElement(root, "Annotations")
        annotation = SubElement(annotations, "Annotation", type=self.tool["name"])
        annotation.append(fromstring(self.tool["annotation_fmi3"]))
        return root
