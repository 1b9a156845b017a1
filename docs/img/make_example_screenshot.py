"""Render ``viewer_springs.png``: the default study blueprint on a SYNTHETIC example study.

The four runs are made up (a closed-form caricature of a spring-rate sweep: gallery pressure
rising linearly with speed until the regulated pressure, then flat, while the eccentricity
falls from 1); they are not model output. Run from the repository root::

    python docs/img/make_example_screenshot.py            # needs xvfb-run + mesa-vulkan-drivers

It writes the recording ``example_synthetic_springs.rrd`` to a temporary folder and the PNG here.
"""

from __future__ import annotations

import subprocess
import tempfile
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from pipeline.recording import RunSeries, level_colour_key, rerun_cli, write_study_recording  # noqa: E402

HERE = Path(__file__).resolve().parent
DISPLACEMENT_M3 = 20e-6            # per revolution at full eccentricity
GALLERY_CONDUCTANCE_M3S_PA = 2.5e-9  # engine gallery as a linear resistance
P_NOMINAL_PA = 3.0e5
Q_NOMINAL_M3S = 2.0e-3


def example_run(run_id: str, regulated_pressure_pa: float, duration_s: float = 60.0) -> pd.DataFrame:
    """Closed-form caricature of one run: speed ramp 800 -> 6000 rpm at 10 Hz."""
    time_s = np.arange(0.0, duration_s + 1e-9, 0.1)
    speed_rpm = 800.0 + (6000.0 - 800.0) * time_s / duration_s
    full_flow_m3s = DISPLACEMENT_M3 * speed_rpm / 60.0
    unregulated_pa = full_flow_m3s / GALLERY_CONDUCTANCE_M3S_PA
    eccentricity_pu = np.minimum(1.0, regulated_pressure_pa / unregulated_pa)
    after_onset = eccentricity_pu < 1.0
    # small damped ringing after the valve cracks open
    t_onset = time_s[np.argmax(after_onset)] if after_onset.any() else duration_s
    ring = np.where(time_s > t_onset, 0.04 * np.exp(-(time_s - t_onset) / 2.0) * np.sin(6.0 * (time_s - t_onset)), 0.0)
    gallery_pa = np.minimum(unregulated_pa, regulated_pressure_pa) * (1.0 + ring)
    pump_flow_m3s = full_flow_m3s * eccentricity_pu
    valve_opening_pu = np.clip(1.6 * (1.0 - eccentricity_pu), 0.0, 1.0)
    control_flow_m3s = 4.0e-5 * valve_opening_pu
    engine_flow_m3s = pump_flow_m3s - control_flow_m3s
    outlet_pa = gallery_pa + 2.0e10 * pump_flow_m3s**2
    return pd.DataFrame({
        "run_id": run_id,
        "time_s": time_s,
        "engine_speed_rpm": speed_rpm,
        "pump_flow_m3s": pump_flow_m3s,
        "engine_flow_m3s": engine_flow_m3s,
        "control_flow_m3s": control_flow_m3s,
        "gallery_pressure_pa": gallery_pa,
        "outlet_pressure_pa": outlet_pa,
        "spring_chamber_pressure_pa": gallery_pa * valve_opening_pu,
        "orifice_dp_pa": outlet_pa - gallery_pa,
        "spool_position_m": 4e-3 * valve_opening_pu,
        "valve_opening_m": 2e-3 * valve_opening_pu,
        "ring_position_m": 3e-3 * (1.0 - eccentricity_pu),
        "eccentricity_m": 3e-3 * eccentricity_pu,
        "drive_power_w": outlet_pa * pump_flow_m3s / 0.85,
        "gallery_pressure_pu": gallery_pa / P_NOMINAL_PA,
        "outlet_pressure_pu": outlet_pa / P_NOMINAL_PA,
        "pump_flow_pu": pump_flow_m3s / Q_NOMINAL_M3S,
        "engine_flow_pu": engine_flow_m3s / Q_NOMINAL_M3S,
        "eccentricity_pu": eccentricity_pu,
        "valve_opening_pu": valve_opening_pu,
    })


def shrink_png(path: Path, width_px: int = 1600, colours: int = 256) -> None:
    """Downscale (the viewer renders at 2x) and palette-quantise the PNG to keep it < 500 KB."""
    from PIL import Image  # only this doc script needs Pillow

    with Image.open(path) as image:
        small = image.convert("RGB").resize((width_px, round(image.height * width_px / image.width)), Image.LANCZOS)
    small.quantize(colours, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


def main() -> None:
    levels = [("spool.spring_rate x0.8", 2.4e5), ("base", 3.0e5), ("spool.spring_rate x1.2", 3.6e5),
              ("spool.spring_rate x1.4", 4.2e5)]
    runs = [RunSeries(f"example{i}", label, example_run(f"example{i}", p), level_colour_key(i, len(levels)))
            for i, (label, p) in enumerate(levels)]
    table = pd.DataFrame({
        "run_id": [r.run_id for r in runs],
        "label": [r.label for r in runs],
        "spool.spring_rate": [0.8, 1.0, 1.2, 1.4],
        "status": "ok",
        "regulated_pressure_pa": [p for _, p in levels],
        "onset_speed_rpm": [p * GALLERY_CONDUCTANCE_M3S_PA / DISPLACEMENT_M3 * 60 for _, p in levels],
        "min_eccentricity_pu": [r.timeseries["eccentricity_pu"].min() for r in runs],
        "oscillating": False,
    })
    with tempfile.TemporaryDirectory() as tmp:
        render(Path(tmp) / "example_synthetic_springs.rrd", runs, table)
    shrink_png(HERE / "viewer_springs.png")


def render(rrd: Path, runs: list[RunSeries], table: pd.DataFrame) -> None:
    """Write the study recording and screenshot it in a virtual X display."""
    print(write_study_recording(rrd, study_name="example (synthetic) spring-rate sweep", runs=runs,
                                run_table=table, properties={"synthetic_example": True}))
    subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1600x1000x24", *rerun_cli(),
                    "--window-size", "1600x1000", "--screenshot-to", str(HERE / "viewer_springs.png"), str(rrd)],
                   check=True, timeout=300)


if __name__ == "__main__":
    main()
