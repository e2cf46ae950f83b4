"""The scenario exported as SSP runs in libcosimpy and follows the fmpy master."""

from __future__ import annotations

import zipfile

import numpy as np

from shovelsim.sim import master
from shovelsim.sim import scenario
from shovelsim.sim import ssp


def test_exported_ssp_runs_in_libcosim_like_the_fmpy_master(tmp_path):
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    sc = scenario.load(scenario.default_scenario(), {"loadpin.noise_rms": 0.0})
    archive = ssp.export(sc, tmp_path / "truck-loading.ssp")
    with zipfile.ZipFile(archive) as zf:
        names = zf.namelist()
        zf.extractall(tmp_path / "ssp")
    assert "SystemStructure.ssd" in names and "resources/ShovelPlantRigid.fmu" in names
    execution = CosimExecution.from_ssp_file(str(tmp_path / "ssp" / "SystemStructure.ssd"))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    slaves = {i.name.decode(): i.index for i in execution.slave_infos()}
    assert set(slaves) == set(sc.fmus)
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(slaves["plant"])}
    probe = [refs["theta1"], refs["theta2"], refs["rope_tension"]]
    phase_ref = {v.name.decode(): v.reference for v in execution.slave_variables(slaves["operator"])}["phase"]
    # after the brake release at 0.5 s, whose exact step the masters differ on, to the end of the loaded swing
    times = np.arange(1.0, 14.51, 0.5)
    cosim, phases = [], []
    for k in range(1, 2001):  # 20 s in the operator's 10 ms samples
        assert execution.simulate_until(k * 10_000_000)
        phases.append(observer.last_integer_values(slaves["operator"], [phase_ref])[0])
        if any(abs(k * 0.01 - t) < 1e-9 for t in times):
            cosim.append(observer.last_real_values(slaves["plant"], probe))
    sc.stop_time = 20.0
    result = master.run(sc, progress=False)
    # the phases change within two operator samples of each other: libcosim hands a 10 ms FMU its inputs
    # on one base step differently, so the operator may see the swing stop a sample later
    def changes(values):
        return [k for k in range(1, len(values)) if values[k] != values[k - 1]]
    ours_phase = result["operator.phase"].astype(int)[1:2001]
    assert len(changes(phases)) == len(changes(ours_phase)) == 4
    assert max(abs(a - b) for a, b in zip(changes(phases), changes(ours_phase))) <= 2
    rows = [int(round(t / sc.record_interval)) for t in times]
    ours = np.array([[result["plant.theta1"][k], result["plant.theta2"][k], result["plant.rope_tension"][k]] for k in rows])
    cosim = np.array(cosim)
    assert np.ptp(ours[:, 0]) > 1.0  # the loaded swing is under way
    assert np.max(np.abs(cosim[:, 0] - ours[:, 0])) < 0.01     # rad
    assert np.max(np.abs(cosim[:, 1] - ours[:, 1])) < 0.002    # rad
    # libcosim hands the 10 ms FMUs' outputs on one base step differently, so transients differ a little
    assert np.max(np.abs(cosim[:, 2] / ours[:, 2] - 1)) < 0.03  # 3 % of the rope tension
    assert np.median(np.abs(cosim[:, 2] / ours[:, 2] - 1)) < 0.002
