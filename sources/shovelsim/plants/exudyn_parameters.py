"""The Exudyn plant's parameters from the machine file (the FMU's build and the plant's tests take them)."""

from __future__ import annotations

from shovelsim import machine
from shovelsim.machine import kinematics
from shovelsim.machine import shovel_model_generated as model
from shovelsim.plants.exudyn_plant import start_state


def exudyn_parameters(overrides: dict | None = None) -> dict:
    """Parameters of the Exudyn plant (shovelsim.plants.exudyn_plant): the rigid plant's, plus the sheave's
    radial inertia, the drum position, the rope, and the start state derived from the generated model."""
    v = machine.load()
    p = machine.fmu_defaults(v)
    p["internal_step"] = 1e-3
    g = machine.derived_geometry(v)
    p.update({"sheave_inertia_radial": 2392.6, "drum_z": g["drum_z"], "drum_x": v["geometry.drum_x"],
              "drum_radius": v["geometry.drum_radius"], "rope_stiffness": v["rope.axial_stiffness"],
              "rope_damping_ratio": v["rope.damping_ratio"], "sheave_mass": v["masses.sheave_mass"],
              "sheave_inertia": v["masses.sheave_inertia"],
              "theta1_start": 0.0, "theta2_start": 0.0, "d3_start": None, "payload_start": 0.0, "hoist_brake_start": True})
    p.update(overrides or {})
    if p["d3_start"] is None:
        p["d3_start"] = kinematics.right_angled(p)[2]
    p.update(start_state(p, model))
    return p
