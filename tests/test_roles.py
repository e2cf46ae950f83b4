"""Roles: the run report, the campaigns and the studies find the plant, the operator, the drives and the load
pin by the role the scenario gives an instance ([scenario.roles]), not by a hard-coded instance name."""

from __future__ import annotations

import re

import pytest

from shovelsim.studies import campaign
from shovelsim.studies import report_run
from shovelsim.sim import scenario
from shovelsim.sim.scenario import ScenarioError

RIGID = scenario.default_scenario()
RENAMED = {"plant": "shovel", "operator": "driver", "processor": "pin_processor"}


def renamed_scenario(tmp_path, roles: bool = True):
    """The default scenario with its plant, operator and processor instances renamed (connector group names,
    after the dot, stay), with or without [scenario.roles] naming them."""
    text = RIGID.read_text()
    for old, new in RENAMED.items():
        text = re.sub(rf"(?<![\w.]){old}\.", f"{new}.", text)
        text = text.replace(f"[fmus.{old}]", f"[fmus.{new}]")
    text = text.replace('name = "truck-loading"', 'name = "renamed"')
    if roles:
        table = ", ".join(f'{role} = "{instance}"' for role, instance in RENAMED.items())
        text = text.replace('reported = "method_ii"', f'reported = "method_ii"\nroles = {{ {table} }}')
    path = tmp_path / "renamed.toml"
    path.write_text(text)
    return path


def test_roles_default_to_the_instance_of_the_roles_name_and_can_be_named(tmp_path):
    assert scenario.load(RIGID).roles == {r: r for r in scenario.ROLES}
    roles = scenario.load(renamed_scenario(tmp_path)).roles
    assert roles == {**{r: r for r in scenario.ROLES}, **RENAMED}


def test_a_renamed_plant_without_its_role_is_refused_before_any_run(tmp_path):
    sc = scenario.load(renamed_scenario(tmp_path, roles=False))
    with pytest.raises(ScenarioError, match="no instance plays the (operator|plant) role"):
        report_run.check_record(sc)


@pytest.mark.parametrize("table, key", [('{ pilot = "driver" }', "scenario.roles.pilot: unknown role"),
                                        ('{ plant = "nowhere" }', "scenario.roles.plant: 'nowhere' is not an instance")])
def test_a_broken_roles_table_names_the_key(tmp_path, table, key):
    path = renamed_scenario(tmp_path)
    path.write_text(re.sub(r"roles = \{.*\}", f"roles = {table}", path.read_text()))
    with pytest.raises(ScenarioError, match=re.escape(key)):
        scenario.load(path)


def test_the_run_report_and_a_campaign_run_follow_the_roles(tmp_path):
    """The renamed scenario gives the default one's per-pass estimates (the same FMUs, other names)."""
    path = renamed_scenario(tmp_path)
    sc = scenario.load(path)
    assert sc.role("plant") == "shovel" and sc.column("operator", "phase") == "driver.phase"
    renamed = report_run.run(path, tmp_path / "renamed", progress=False)
    default = report_run.run(RIGID, tmp_path / "default", progress=False)
    assert len(renamed["passes"]) == len(default["passes"]) == 4
    for a, b in zip(renamed["passes"], default["passes"]):
        assert a["payload_true"] == b["payload_true"]
        assert a["estimates"]["method_ii"]["payload_estimate"] == pytest.approx(b["estimates"]["method_ii"]["payload_estimate"], rel=1e-9)
    spec = {"number": 0, "mount_error_deg": 0.5, "noise_seed": 3, "plant": None, "noise_rms": None, "parameters": {},
            "passes": [{"payload_kg": 60000.0, "swing_deg": 90.0, "dig_resistance_N": 150000.0, "brake_in_swing": False}]}
    out = campaign.run_one(str(path), 25.0, spec, str(tmp_path / "run"))
    assert "error" not in out, out.get("error")
    assert out["plant"] == "ShovelPlantRigid" and len(out["passes"]) == 1 and "mount_offset_deg" in out
