"""Sweep throughput with 1 and 2 Dask workers, side by side.

    .venv/bin/python benchmarks/bench_sweep.py [--runs 8] [--trials 4] [--repeats 3]

Each repetition runs the same sweep (``--runs`` learning runs of ``--trials`` full 3600-sample
trials through the FMUs, z-axis β varied) once on a LocalCluster of 1 worker process and
once on one of 2, alternating, on clusters that are already up and warmed (one run per
worker done before timing; the FMUs built beforehand into a shared folder). Reported:
median wall time and throughput (runs/s) per worker count, and the ratio of the 2-worker
to the 1-worker throughput (goal on a 2-core machine: >= 1.8). Cluster start-up is
reported separately. Nothing is asserted.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import statistics
import sys
import tempfile
import time

from distributed import Client

from lic.build import build_fmus
from lic.sweep import local_cluster, run_sweep, spec_from_dict

OTHER_LOAD: list = []


def make_spec(runs: int, trials: int, samples: int, tag: str):
    return spec_from_dict({
        "name": f"bench-{tag}",
        "scenario": {"trial": {"trials": trials, "samples": samples}},
        "grid": {"controller.beta[1]": {"linspace": [0.8, 1.6, runs]}},
    })


HZ = os.sysconf("SC_CLK_TCK")


def machine_busy_ticks() -> int:
    """CPU ticks spent busy by the whole machine so far (/proc/stat)."""
    with open("/proc/stat") as fh:
        fields = [int(v) for v in fh.readline().split()[1:]]
    return sum(fields[:8]) - fields[3] - fields[4]  # all but idle and iowait


def process_ticks(pids) -> int:
    """User + system CPU ticks of the given processes (/proc/<pid>/stat)."""
    total = 0
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            total += int(fields[11]) + int(fields[12])
        except OSError:
            pass
    return total


def timed_sweep(client, spec, build_dir, out_root: Path, label: str) -> float:
    """Wall time of one sweep; also prints the CPUs other processes used meanwhile."""
    out = Path(tempfile.mkdtemp(prefix=f"{label}-", dir=out_root))
    pids = [os.getpid(), *client.run(os.getpid).values()]
    busy0, ours0 = machine_busy_ticks(), process_ticks(pids)
    start = time.perf_counter()
    result = run_sweep(spec, out, client=client, build_dir=build_dir, progress=False)
    elapsed = time.perf_counter() - start
    others = ((machine_busy_ticks() - busy0) - (process_ticks(pids) - ours0)) / HZ / elapsed
    OTHER_LOAD.append(others)
    if result.failed:
        bad = result.table[result.table["status"] != "ok"]
        raise RuntimeError(f"benchmark sweep had {result.failed} failed runs:\n"
                           + "\n".join(f"{r['run_id']} {r['status']}: {r['error']!r} "
                                       f"(worker {r['worker']!r})"
                                       for r in bad.to_dict("records")))
    walls = result.table["wall_time_s"]
    per_worker = result.table.groupby("worker").size().to_dict()
    print(f"    {label}: run wall time median {walls.median():.2f} s; runs per worker "
          f"{sorted(per_worker.values())}; other processes used {others:.2f} CPUs", flush=True)
    return elapsed


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=24, help="runs per sweep (default 24)")
    parser.add_argument("--trials", type=int, default=4, help="trials per run (default 4)")
    parser.add_argument("--samples", type=int, default=3600, help="samples per trial (default 3600)")
    parser.add_argument("--repeats", type=int, default=3, help="repetitions (default 3)")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        tmp = Path(tmp)
        build_dir = tmp / "fmus"
        build_fmus(build_dir)
        clients, startup = {}, {}
        try:
            for n in (1, 2):
                t0 = time.perf_counter()
                cluster = local_cluster(n)
                client = Client(cluster)
                startup[n] = time.perf_counter() - t0
                clients[n] = (cluster, client)
                # warm-up: one short run per worker (imports, FMU extraction paths)
                timed_sweep(client, make_spec(n, 1, 240, f"warm{n}"), build_dir, tmp, f"warm{n}")
                OTHER_LOAD.clear()
            times = {1: [], 2: []}
            for rep in range(args.repeats):
                for n in ((1, 2) if rep % 2 == 0 else (2, 1)):
                    spec = make_spec(args.runs, args.trials, args.samples, f"r{rep}")
                    elapsed = timed_sweep(clients[n][1], spec, build_dir, tmp, f"w{n}-r{rep}")
                    times[n].append(elapsed)
                    print(f"  repeat {rep}: {n} worker(s) {elapsed:7.2f} s "
                          f"({args.runs / elapsed:.3f} runs/s)", flush=True)
        finally:
            for cluster, client in clients.values():
                client.close()
                cluster.close()

    med = {n: statistics.median(v) for n, v in times.items()}
    print(f"\nsweep of {args.runs} runs x {args.trials} trials x {args.samples} samples "
          f"through the FMUs, {os.cpu_count()} CPUs, median of {args.repeats}:")
    print(f"{'workers':>8} {'wall s':>8} {'runs/s':>8} {'cluster start s':>16}")
    for n in (1, 2):
        print(f"{n:8d} {med[n]:8.2f} {args.runs / med[n]:8.3f} {startup[n]:16.2f}")
    ratio = med[1] / med[2]
    print(f"throughput ratio 2 workers / 1 worker: {ratio:.2f} (goal >= 1.8); other processes "
          f"used {statistics.median(OTHER_LOAD):.2f} CPUs (median over the timed sweeps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
