"""Alignment sensitivity: rope-force error against pin mounting error (cf. report Figure 2.11).

The processor assumes phi = psi1 - psi2 with the nominal psi2; a pin actually mounted at
psi2 + dphi reads a load angle dphi too small, so alpha is 2 dphi too small and
Tp = P / (2 cos(alpha/2)) is off by cos(alpha/2) / cos(alpha/2 - dphi) (noise off).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from shovelsim.paths import fmu_path
from shovelsim.sim.fmu import Fmu
from shovelsim.studies.loadpin_chain import PSI2, pin_force

MOUNTING_ERRORS_DEG = np.arange(-5.0, 5.01, 1.0)
ALPHAS_DEG = (56.5, 65.0, 73.0, 85.0)  # right-angled .. carry .. a steep dipper-side leg
TENSION = 2.0e6  # [N]


def tension_ratio(dphi_deg: np.ndarray, alpha_deg: float, tension: float = TENSION, fmi_version: int = 2) -> np.ndarray:
    """Fp(dphi) / Fp(0) from the FMUs: sensor mounted at psi2 + dphi, processor nominal."""
    fx, fy = pin_force(tension, math.radians(alpha_deg))
    results = []
    with Fmu(fmu_path("LoadPinProcessor", fmi_version)) as processor:
        for dphi in dphi_deg:
            params = {"noise_rms": 0.0, "conditioner_accuracy": 0.0, "mount_angle": PSI2 + math.radians(dphi),
                      "force_x": float(fx), "force_y": float(fy)}
            with Fmu(fmu_path("LoadPinSensor", fmi_version), parameters=params) as sensor:
                processor.set(Vm_x=sensor.get("Vm_x"), Vm_y=sensor.get("Vm_y"))
                processor.step(processor.get("sample_period"))
                status = processor.get("status")
                results.append(processor.get("rope_tension") if status == 0 else math.nan)
    results = np.array(results)
    zero = results[np.argmin(np.abs(np.asarray(dphi_deg)))]
    return results / zero


def main(out_dir: Path) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = {}
    fig, ax = plt.subplots(figsize=(8, 5))
    for alpha in ALPHAS_DEG:
        ratio = tension_ratio(MOUNTING_ERRORS_DEG, alpha)
        table[f"{alpha:g}"] = ratio.tolist()
        ax.plot(MOUNTING_ERRORS_DEG, ratio, "o-", label=f"alpha = {alpha:g} deg")
        print(f"alpha {alpha:5.1f} deg: Fp(dphi)/Fp(0) = " +
              " ".join(f"{d:+.0f}:{r:.3f}" for d, r in zip(MOUNTING_ERRORS_DEG, ratio)))
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("pin mounting error dphi [deg]")
    ax.set_ylabel("rope force ratio Fp(dphi) / Fp(0)")
    ax.set_title("Alignment sensitivity of the load-pin rope force")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out_dir / "alignment.png", dpi=110)
    plt.close(fig)
    summary = {"mounting_error_deg": MOUNTING_ERRORS_DEG.tolist(), "ratio_by_alpha_deg": table}
    (out_dir / "alignment.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"wrote {out_dir / 'alignment.png'}, {out_dir / 'alignment.json'}")
    return summary
