"""Benchmark: the analysis of the default scenario (target: under 2 s).

Run as ``python benchmarks/bench_analysis.py [repetitions]``; prints the median and spread of

* ``lic.analysis.analyze(default_scenario())`` in a warm process (the target);
* ``lic analyze`` end to end in a fresh process (Python start-up and the imports of
  python-control, scipy.signal and matplotlib included);
* ``analyze(default_scenario(), time_varying=True)`` (the ``--time-varying`` option; no target).
"""
from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path

from lic.analysis import analyze
from lic.scenario import default_scenario


def _timed(func, repetitions: int) -> list[float]:
    times = []
    for _ in range(repetitions):
        start = time.perf_counter()
        func()
        times.append(time.perf_counter() - start)
    return times


def _line(label: str, times: list[float]) -> str:
    return (f"{label}: median {statistics.median(times):.3f} s, min {min(times):.3f} s, "
            f"max {max(times):.3f} s over {len(times)} repetitions")


def main(repetitions: int = 5) -> None:
    scenario = default_scenario()
    analyze(scenario)                                   # warm-up (imports, caches)
    print(_line("analyze(default_scenario())", _timed(lambda: analyze(scenario), repetitions)))
    lic = Path(sys.executable).with_name("lic")
    cli = [str(lic), "analyze"] if lic.exists() else [sys.executable, "-m", "lic.cli", "analyze"]
    print(_line("lic analyze (fresh process)", _timed(
        lambda: subprocess.run(cli, check=True, capture_output=True), repetitions)))
    print(_line("analyze(default_scenario(), time_varying=True)",
                _timed(lambda: analyze(scenario, time_varying=True), max(1, repetitions // 2))))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
