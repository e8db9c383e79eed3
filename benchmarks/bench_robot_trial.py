"""One trial of the paper's task on the UR5 through both FMUs, beside the SCARA's (goal: <= 1 s).

Run from the project folder (needs the ``robots`` extra: pinocchio, example-robot-data)::

    .venv/bin/python benchmarks/bench_robot_trial.py                 # 9 reps, 3600 samples
    .venv/bin/python benchmarks/bench_robot_trial.py --reps 5 --json out.json

Per rep, interleaved after one warm-up trial each: a learning trial of
``examples/ur5-plane.toml`` through the controller FMU (6 axes) and the RobotPlant FMU with
:class:`lic.master.CoSimulation` (Gauss-Seidel, every value through fmpy's ctypes calls into
the FMUs' native layer), the same trial on the cores in-process (:mod:`lic.reference_run`),
and the SCARA's default trial through its two FMUs (benchmark 1 of ``benchmarks/run.py``).
Reported: wall and process time, median and range; the plant core's share of the robot
trial (its ``step`` + ``Ẍ`` in-process). Nothing here asserts a time.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOAL_S = 1.0


class FmuTrial:
    def __init__(self, name, scenario, paths):
        from lic.master import CoSimulation

        self.name, self.scenario = name, scenario
        self.heights = scenario.contact_heights()
        self.cosim = CoSimulation(paths["controller"], paths["plant"],
                                  controller_name=f"bench-{name}-{os.getpid()}",
                                  algorithm=scenario.master)
        self.k = 0

    def __call__(self):
        k = self.k % len(self.heights)
        wall, cpu = time.perf_counter(), time.process_time()
        self.cosim.run_trial(self.scenario, self.k, self.heights[k])
        self.k += 1
        return time.perf_counter() - wall, time.process_time() - cpu

    def close(self):
        self.cosim.close()


class InProcessTrial:
    def __init__(self, name, scenario):
        from lic.reference_run import make_controller
        from lic_controller.memory import MemoryStore

        self.name, self.scenario = name, scenario
        self.heights = scenario.contact_heights()
        self.controller = make_controller(scenario, store=MemoryStore(), key=f"bench-{name}")
        self.k = 0

    def __call__(self):
        from lic.reference_run import run_trial_in_process

        k = self.k % len(self.heights)
        wall, cpu = time.perf_counter(), time.process_time()
        if self.k:
            self.controller.next_trial()
        run_trial_in_process(self.scenario, self.controller, self.k, self.heights[k])
        self.k += 1
        return time.perf_counter() - wall, time.process_time() - cpu

    def close(self):
        pass


def plant_share(scenario) -> float:
    """Process time of the robot plant core's ``set_torque``, ``Ẍ`` and ``step`` over one
    in-process trial [s] (the controller's torques of a feedback-only trial)."""
    from lic.reference_run import make_controller
    from lic.robots import make_plant
    from lic_controller.memory import MemoryStore

    controller = make_controller(scenario, store=MemoryStore(), learning=False)
    plant = make_plant(scenario, scenario.contact_heights()[0])
    h, spent = scenario.grid.step_size, 0.0
    for _ in range(scenario.grid.samples):
        T, _, _ = controller.step(plant.X, plant.Xdot, plant.force)
        cpu = time.process_time()
        plant.set_torque(T)
        plant.acceleration
        plant.step(h)
        spent += time.process_time() - cpu
    return spent


def main(argv=None) -> int:
    from lic.build import build_for, build_fmus
    from lic.scenario import default_scenario, load_scenario

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=9)
    ap.add_argument("--samples", type=int, default=3600)
    ap.add_argument("--build-dir", default=None, help="where the FMUs are built (default: a temporary folder)")
    ap.add_argument("--json", default=None, help="write the numbers here")
    args = ap.parse_args(argv)
    ur5 = load_scenario(str(ROOT / "examples" / "ur5-plane.toml")).with_overrides(
        {"trial": {"samples": args.samples}})
    scara = default_scenario().with_overrides({"trial": {"samples": args.samples}})
    with tempfile.TemporaryDirectory(prefix="bench-robot-") as tmp:
        build = Path(args.build_dir or tmp)
        runners = [FmuTrial("ur5-fmu", ur5, build_for(ur5, build)),
                   InProcessTrial("ur5-in-process", ur5),
                   FmuTrial("scara-fmu", scara, build_fmus(build))]
        walls = {r.name: [] for r in runners}
        cpus = {r.name: [] for r in runners}
        try:
            for r in runners:                 # warm-up: imports, the URDF, caches
                r()
            for _ in range(args.reps):
                for r in runners:
                    wall, cpu = r()
                    walls[r.name].append(wall)
                    cpus[r.name].append(cpu)
        finally:
            for r in runners:
                r.close()
    plant = plant_share(ur5)
    out = {"samples": args.samples, "reps": args.reps, "goal_s": GOAL_S,
           "plant_core_cpu_s": plant, "cpus": os.cpu_count()}
    print(f"one trial of {args.samples} samples, {args.reps} reps (median, min-max), wall and process time:")
    for name in walls:
        w, c = walls[name], cpus[name]
        out[name] = {"median_s": statistics.median(w), "min_s": min(w), "max_s": max(w),
                     "cpu_median_s": statistics.median(c), "runs_s": w, "cpu_runs_s": c}
        print(f"  {name:15s} {statistics.median(w):6.3f} s ({min(w):.3f}-{max(w):.3f}), "
              f"process {statistics.median(c):6.3f} s")
    ur5_fmu = out["ur5-fmu"]["median_s"]
    print(f"UR5 through both FMUs: {ur5_fmu:.3f} s (goal <= {GOAL_S:g} s: "
          f"{'met' if ur5_fmu <= GOAL_S else 'NOT met'}); the plant core alone "
          f"{plant:.3f} s of process time in-process")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
