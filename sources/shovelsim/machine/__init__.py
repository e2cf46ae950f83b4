"""The machine file ``models/ph4100.toml``: values, their sources, and the geometry derived from them.

    values = machine.load()          # {"geometry.boom_angle": 0.785..., ...}, SI
    params = machine.model_parameters(values)   # what the generated shovel model takes

Each entry of the file is ``key = { value = ..., source = "..." }``; a missing source, or a
source that is neither cited nor marked *assumed*, is an error naming the key.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from shovelsim.errors import ShovelsimError
from shovelsim.paths import MODELS

MACHINE_FILE = MODELS / "ph4100.toml"
GRAVITY = 9.80665  # [m/s^2], standard gravity


OVERLOAD_MARGIN = 1.3  # the hypothesis range over the rated maximum payload
PAYLOAD_LIMIT_FACTOR = 2.0  # the heaviest pass a cycle table may ask for, over the rated maximum payload


class MachineError(ShovelsimError, ValueError):
    pass


def load(path: Path = MACHINE_FILE) -> dict[str, float]:
    """Flat ``section.key -> value`` of the machine file, every value with its source checked."""
    try:
        doc = tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as err:
        raise MachineError(f"{path}: not valid TOML: {err}") from err
    values = {}
    for section, entries in doc.items():
        for key, entry in entries.items():
            name = f"{section}.{key}"
            if not isinstance(entry, dict) or "value" not in entry or "source" not in entry:
                raise MachineError(f"{path}: {name} must be {{ value = ..., source = \"...\" }}")
            source = entry["source"]
            if not any(word in source for word in ("report", "SPEC", "DESIGN", "assumed")):
                raise MachineError(f"{path}: {name}: source {source!r} cites neither the report/SPEC nor says 'assumed'")
            values[name] = entry["value"]
    return values


def derived_geometry(v: dict[str, float]) -> dict[str, float]:
    """Sheave centre, saddle position and drum height from the boom and psi1."""
    c, s = math.cos(v["geometry.boom_angle"]), math.sin(v["geometry.boom_angle"])
    fx, fz = v["geometry.boom_foot_x"], v["geometry.boom_foot_z"]
    sheave = (fx + v["geometry.boom_length"] * c, fz + v["geometry.boom_length"] * s)
    saddle = (fx + v["geometry.saddle_distance"] * c, fz + v["geometry.saddle_distance"] * s)
    # The cabin-side leg leaves the top of the sheave towards the drum at psi1 below the horizontal
    # and meets the drum tangentially on its top: place the drum centre on that line at drum_x.
    psi1 = v["geometry.psi1"]
    normal = (math.cos(math.pi / 2 + psi1), math.sin(math.pi / 2 + psi1))
    direction = (-math.cos(psi1), -math.sin(psi1))
    rs, rd = v["geometry.sheave_radius"], v["geometry.drum_radius"]
    t1 = (sheave[0] + rs * normal[0], sheave[1] + rs * normal[1])
    leg = (v["geometry.drum_x"] + rd * normal[0] - t1[0]) / direction[0]
    drum_z = t1[1] + leg * direction[1] - rd * normal[1]
    return {"sheave_x": sheave[0], "sheave_z": sheave[1], "saddle_x": saddle[0], "saddle_z": saddle[1],
            "drum_z": drum_z, "cabin_leg_length": leg}


def model_parameters(v: dict[str, float] | None = None) -> dict[str, float]:
    """The parameters of the generated shovel model (see shovel_model.PARAMETERS), SI."""
    v = load() if v is None else v
    g = derived_geometry(v)
    return {
        "sheave_x": g["sheave_x"], "sheave_z": g["sheave_z"],
        "saddle_x": g["saddle_x"], "saddle_z": g["saddle_z"],
        "sheave_radius": v["geometry.sheave_radius"], "psi1": v["geometry.psi1"],
        "handle_length": v["geometry.handle_length"], "handle_mass": v["masses.handle_mass"],
        "handle_inertia": v["masses.handle_inertia"], "dipper_mass": v["masses.dipper_mass"],
        "dipper_inertia": v["masses.dipper_inertia"], "dipper_com_along": v["masses.dipper_com_along"],
        "dipper_com_normal": v["masses.dipper_com_normal"], "payload_com_along": v["masses.payload_com_along"],
        "payload_com_normal": v["masses.payload_com_normal"], "house_inertia": v["masses.house_inertia"],
        "swing_ratio": v["swing.gear_ratio"],
        "swing_inertia": v["swing.motors"] * v["swing.motor_inertia"],
        "crowd_ratio": v["crowd.force_per_torque"],
        "crowd_inertia": v["crowd.motors"] * v["crowd.motor_inertia"],
        "gravity": GRAVITY,
    }


def fmu_defaults(v: dict[str, float] | None = None) -> dict[str, float]:
    """Every name an FMU interface may take its start value from (``start = { machine = "name" }``):
    the machine file's ``section.key`` entries, the generated model's parameters and the plant's."""
    v = load() if v is None else v
    out = dict(v)
    out.update(model_parameters(v))
    out.update({
        "hoist_ratio": v["hoist.rope_force_per_torque"],
        "hoist_inertia": v["hoist.motors"] * v["hoist.motor_inertia"],
        "swing_coulomb": v["swing.motors"] * v["swing.coulomb_friction"],
        "swing_viscous": v["swing.motors"] * v["swing.viscous_friction"],
        "crowd_coulomb": v["crowd.motors"] * v["crowd.coulomb_friction"],
        "crowd_viscous": v["crowd.motors"] * v["crowd.viscous_friction"],
        "hoist_coulomb": v["hoist.motors"] * v["hoist.coulomb_friction"],
        "hoist_viscous": v["hoist.motors"] * v["hoist.viscous_friction"],
        "brake_torque": v["hoist.brake_torque"],
        "brake_lock_speed": v["hoist.brake_lock_speed"],
        "friction_speed": v["numerics.friction_speed"],
        "dig_speed": v["numerics.dig_speed"],
        "stop_stiffness": v["numerics.crowd_stop_stiffness"],
        "stop_damping": v["numerics.crowd_stop_damping"],
        "crowd_min": v["geometry.crowd_min"],
        "crowd_max": v["geometry.crowd_max"],
        "pin_mount_angle": v["geometry.pin_mount_angle"],
        "cabin_leg_length": derived_geometry(v)["cabin_leg_length"],
        # the estimator's hypotheses reach 130 % of the rated maximum: overloads lie inside, not on the edge
        "hypothesis_payload_max": OVERLOAD_MARGIN * v["masses.payload_max"],
        # no dipper holds twice its rated payload: a pass asking for more is a unit slip (grams, a typo)
        "payload_limit": PAYLOAD_LIMIT_FACTOR * v["masses.payload_max"],
    })
    from shovelsim.machine.kinematics import right_angled
    out["right_angled_d3"] = right_angled(out)[2]  # handle horizontal, bail pin under the sheave's front
    return out
