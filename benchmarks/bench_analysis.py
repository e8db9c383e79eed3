"""Benchmark: ``lic.analysis.analyze`` of the default scenario (target: under 2 s).

Run as ``python benchmarks/bench_analysis.py [repetitions]``; prints the median and spread.
"""
from __future__ import annotations

import statistics
import sys
import time

from lic.analysis import analyze
from lic.scenario import default_scenario


def main(repetitions: int = 5) -> None:
    scenario = default_scenario()
    analyze(scenario)                                   # warm-up (imports, caches)
    times = []
    for _ in range(repetitions):
        start = time.perf_counter()
        analyze(scenario)
        times.append(time.perf_counter() - start)
    print(f"analyze(default_scenario()): median {statistics.median(times):.3f} s, "
          f"min {min(times):.3f} s, max {max(times):.3f} s over {repetitions} repetitions")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
