"""Export a scenario as SSP 1.0 (``shovelsim export-ssp SCENARIO OUT.ssp``).

The archive holds ``SystemStructure.ssd`` and the FMUs under ``resources/``: one component per
FMU with its connectors, the scenario's parameters as inline parameter bindings, the
connections, and a default experiment. The OSP annotations (fixed-step algorithm with the base
step, a step-size hint per component) carry the rates, so libcosim runs the same system.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

from shovelsim import files
from shovelsim.sim.fmu import kind
from shovelsim.sim.scenario import Scenario

NAMESPACES = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
              'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
              'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
              'xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"')


def _value(type_: str, value) -> str:
    if type_ == "Boolean":
        return "true" if value else "false"
    if type_ == "Real":
        return repr(float(value))
    return str(value)


def system_structure(scenario: Scenario) -> str:
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssd:SystemStructureDescription {NAMESPACES} version="1.0" name={quoteattr(scenario.name)}>',
             f'  <ssd:System name={quoteattr(scenario.name)} description={quoteattr(scenario.description)}>',
             "    <ssd:Elements>"]
    for name, spec in scenario.fmus.items():
        used = {c.output for c in scenario.connections if c.source == name}
        used |= {c.input for c in scenario.connections if c.target == name}
        used |= {v for f, v in scenario.record if f == name}
        lines.append(f'      <ssd:Component name={quoteattr(name)} source="resources/{spec.path.name}">')
        lines.append("        <ssd:Connectors>")
        for var in spec.variables.values():
            if var.name in used:
                role = "output" if var.causality == "output" else "input" if var.causality == "input" else "parameter"
                lines.append(f'          <ssd:Connector name={quoteattr(var.name)} kind="{role}"><ssc:{kind(var)}/></ssd:Connector>')
        lines.append("        </ssd:Connectors>")
        if spec.parameters:
            lines += ["        <ssd:ParameterBindings>", "          <ssd:ParameterBinding>", "            <ssd:ParameterValues>",
                      f'              <ssv:ParameterSet version="1.0" name={quoteattr(name + "-parameters")}>',
                      "                <ssv:Parameters>"]
            for pname, value in spec.parameters.items():
                type_ = kind(spec.variables[pname])
                lines.append(f'                  <ssv:Parameter name={quoteattr(pname)}><ssv:{type_} value={quoteattr(_value(type_, value))}/></ssv:Parameter>')
            lines += ["                </ssv:Parameters>", "              </ssv:ParameterSet>", "            </ssd:ParameterValues>",
                      "          </ssd:ParameterBinding>", "        </ssd:ParameterBindings>"]
        lines += ["        <ssd:Annotations>", '          <ssc:Annotation type="com.opensimulationplatform">',
                  f'            <osp:StepSizeHint value="{spec.step!r}"/>', "          </ssc:Annotation>",
                  "        </ssd:Annotations>", "      </ssd:Component>"]
    lines.append("    </ssd:Elements>")
    lines.append("    <ssd:Connections>")
    for c in scenario.connections:
        lines.append(f'      <ssd:Connection startElement="{c.source}" startConnector="{c.output}" '
                     f'endElement="{c.target}" endConnector="{c.input}"/>')
    lines += ["    </ssd:Connections>", "  </ssd:System>",
              f'  <ssd:DefaultExperiment startTime="0.0" stopTime="{scenario.stop_time!r}">',
              "    <ssd:Annotations>", '      <ssc:Annotation type="com.opensimulationplatform">',
              f'        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{scenario.base_step!r}"/></osp:Algorithm>',
              "      </ssc:Annotation>", "    </ssd:Annotations>", "  </ssd:DefaultExperiment>",
              "</ssd:SystemStructureDescription>"]
    return "\n".join(lines) + "\n"


def export(scenario: Scenario, out: Path) -> Path:
    out = Path(out)
    with files.replacing(out) as temporary:  # a failed write leaves an earlier file as it was
        with zipfile.ZipFile(temporary, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("SystemStructure.ssd", system_structure(scenario))
            for spec in {s.path.name: s for s in scenario.fmus.values()}.values():
                zf.write(spec.path, f"resources/{spec.path.name}")
    return out
