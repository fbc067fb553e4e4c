"""`make bench`: every benchmark, printing its figures (no asserts)."""
from __future__ import annotations

import importlib
import pkgutil
import sys
import time

import tests.benchmarks as pkg

ORDER = ["bench_refraction", "bench_triangulate", "bench_centreline", "bench_render", "bench_turbid",
         "bench_centreline_accuracy", "bench_calib_imu", "bench_calibration"]


def main(argv=None) -> int:
    names = [m.name for m in pkgutil.iter_modules(pkg.__path__) if m.name.startswith("bench_")]
    names = [n for n in ORDER if n in names] + sorted(n for n in names if n not in ORDER)
    only = set(argv or sys.argv[1:])
    for name in names:
        if only and name not in only and name.removeprefix("bench_") not in only:
            continue
        print(f"\n== {name} ==", flush=True)
        t0 = time.perf_counter()
        importlib.import_module(f"tests.benchmarks.{name}").run()
        print(f"({name}: {time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
