"""One error base: every error shovelsim reports in one line derives from ShovelsimError, and keeps its cause."""

from __future__ import annotations

import pytest

from shovelsim.codegen import build
from shovelsim.studies import campaign
from shovelsim.studies import campaign_report
from shovelsim.codegen import fmi_interface
from shovelsim.sim import fmu
from shovelsim import machine
from shovelsim.sim import scenario
from shovelsim.errors import ShovelsimError


@pytest.mark.parametrize("error", [build.BuildError, campaign.CampaignError, campaign_report.ReportError,
                                   fmi_interface.InterfaceError, fmu.FmuError, machine.MachineError,
                                   scenario.ScenarioError])
def test_every_reported_error_has_the_one_base(error):
    assert issubclass(error, ShovelsimError)


def test_a_re_raised_error_keeps_its_cause(tmp_path):
    path = tmp_path / "interface.toml"
    path.write_text("[fmu\n")
    with pytest.raises(fmi_interface.InterfaceError) as err:
        fmi_interface.load(path)
    assert err.value.__cause__ is not None and "not valid TOML" in str(err.value)
    with pytest.raises(fmu.FmuError) as err:
        with fmu.Fmu(build.fmu_path("LoadPinSensor", 2)) as sensor:
            sensor.get("no_such_variable")
    assert isinstance(err.value.__cause__, KeyError)


def test_a_signal_whose_exception_python_ignored_is_raised_again_at_the_next_check():
    """SIGTERM handled inside a __del__ (Python prints its exception and goes on: a run would have finished and put
    its results in place): check_interrupted() raises it again."""
    import subprocess
    import sys
    program = (
        "import os, signal\n"
        "from shovelsim.errors import Terminated, check_interrupted, raise_on_termination\n"
        "raise_on_termination()\n"
        "class Dying:\n"
        "    def __del__(self):\n"
        "        os.kill(os.getpid(), signal.SIGTERM)\n"
        "        sum(range(1000))  # the handler runs here, inside __del__\n"
        "dying = Dying()\n"
        "del dying\n"
        "print('went on')\n"
        "try:\n"
        "    check_interrupted()\n"
        "except Terminated as err:\n"
        "    print('raised again', err.signal)\n")
    done = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=60)
    assert "Exception ignored" in done.stderr and done.stdout.split("\n")[:2] == ["went on", "raised again 15"]
