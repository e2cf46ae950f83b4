"""The scenario exported as SSP runs in libcosimpy and follows the fmpy master."""

from __future__ import annotations

import zipfile

import numpy as np

from shovelsim import master, scenario, ssp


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
    times = np.arange(1.0, 20.01, 0.5)  # after the brake release at 0.5 s, whose exact step the masters differ on
    cosim = []
    for t in times:
        assert execution.simulate_until(int(round(t * 1e9)))
        cosim.append(observer.last_real_values(slaves["plant"], probe))
    sc.stop_time = 20.0
    result = master.run(sc, progress=False)
    rows = [int(round(t / sc.record_interval)) for t in times]
    ours = np.array([[result["plant.theta1"][k], result["plant.theta2"][k], result["plant.rope_tension"][k]] for k in rows])
    cosim = np.array(cosim)
    assert np.ptp(ours[:, 0]) > 1.0  # the loaded swing is under way
    assert np.max(np.abs(cosim[:, 0] - ours[:, 0])) < 0.01     # rad
    assert np.max(np.abs(cosim[:, 1] - ours[:, 1])) < 0.002    # rad
    # libcosim hands the 10 ms FMUs' outputs on one base step differently, so transients differ a little
    assert np.max(np.abs(cosim[:, 2] / ours[:, 2] - 1)) < 0.03  # 3 % of the rope tension
    assert np.median(np.abs(cosim[:, 2] / ours[:, 2] - 1)) < 0.002
