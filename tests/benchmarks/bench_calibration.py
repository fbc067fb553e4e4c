"""Wall time of each calibration on its default data set (and its errors):
runs `bsl calibrate study` into a temporary folder (rendering dominates: 29 min
on 2 cores shared with other jobs, docs/notes.md; the camera-IMU figure includes
rendering its 400-frame sequence)."""
from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path


def run() -> dict:
    from bsl_studies.calibration_study import run_study

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        study = run_study(Path(tmp) / "study", progress=False)
        total = time.perf_counter() - t0
        summary = json.loads((Path(tmp) / "study" / "study.json").read_text())
        print(study.markdown)
    t = summary["times"]
    print(f"calibration wall time (detection + estimation, rendering excluded): stereo {t['stereo_s']:.1f} s, "
          f"port {t['port_s']:.1f} s (both cameras), camera-IMU {t['imu_s']:.1f} s (incl. rendering its "
          f"sequence and 5 IMU seeds); whole study {total:.0f} s", flush=True)
    return summary


if __name__ == "__main__":
    run()
