"""Where a trial's time goes: the parts of one FMU trial, each measured on its own.

Run from the project folder::

    .venv/bin/python benchmarks/profile_trial.py                  # time, all parts
    .venv/bin/python benchmarks/profile_trial.py --callgrind      # instructions, all parts
    .venv/bin/python benchmarks/profile_trial.py --parts loop,floor --reps 21

The parts, each one trial of the default scenario (3600 samples):

``loop``
    the master's stepping loop (:meth:`lic.master.CoSimulation._step` over
    :data:`lic.master.ORDERINGS`) on stand-in FMUs whose FMI functions are a C function that
    returns at once: the master's Python and ctypes' cost of the 7 calls of a step;
``floor``
    the bare FMU pair (``benchmarks/floor.py``) through that loop and the FMUs' native layer:
    the 7 calls with no model (what ``benchmarks/run.py`` reports as the floor);
``fmu``
    the real FMUs' trial (:meth:`lic.master.CoSimulation.run_trial`, benchmark 1);
``slaves``
    the two real slave objects driven from Python without FMI, as the native layer drives
    them: the values copied between their shared cells, their ``do_step``, the plant's
    ``Xddot`` by its core: the slaves' Python and the cores, without the layer, ctypes or
    the master;
``bare-slaves``
    the same for the bare slaves (no model): ``slaves`` minus ``bare-slaves`` is what the
    models add to the floor;
``controller``, ``plant``
    the controller core stepping the trial's recorded measurements, the plant core the
    trial's recorded torques, as the in-process engine calls them (``step_lists``;
    ``set_torque``, ``step``, ``acceleration_at_start``);
``kernels``
    only the two compiled kernels of a sample, called through ctypes with their inputs put
    in their buffers (the controller's law, the plant's ``q̈`` and step): the arithmetic;
``in-process``
    the in-process trial (:func:`lic.reference_run.run_trial_in_process`, benchmark 2).

Time: each part's thread CPU time per sample (microseconds), the parts interleaved, the
minimum and the median over ``--reps``. Instructions (``--callgrind``): every part runs in
its own ``valgrind --tool=callgrind`` process twice, with ``--reps 0`` and ``--reps 2``
after one warm-up; the difference / 2 is the part's instructions per trial, independent of
the machine's load. Nothing here asserts anything.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "benchmarks")]

PARTS = ("loop", "floor", "fmu", "slaves", "bare-slaves", "controller", "plant", "kernels",
         "in-process")


class _Parts:
    """The parts as callables of one trial each (built on first use)."""

    def __init__(self, build_dir: Path):
        from lic.build import build_fmus
        from lic.scenario import default_scenario
        self.scenario = default_scenario()
        self.paths = build_fmus(build_dir)
        self.build_dir = build_dir
        self._recorded = None
        self._closers = []

    # -- a recorded trial (inputs for the replays) ----------------------------------------
    def recorded(self):
        if self._recorded is None:
            from lic.reference_run import run_in_process
            self._recorded = run_in_process(self.scenario, trials=1)[0]
        return self._recorded

    def make(self, part: str):
        return getattr(self, "_" + part.replace("-", "_"))()

    def _loop(self):
        from bench_master_loop import _loop_of
        import lic.master
        s = self.scenario
        n, h = s.grid.samples, s.grid.step_size
        return _loop_of(lic.master, s.master, n, h, False)   # no sensor model

    def _floor(self):
        from floor import FloorTrial, build_bare_pair
        runner = FloorTrial(self.scenario, build_bare_pair(self.build_dir / "bare", native=True))
        self._closers.append(runner.close)
        return runner.run

    def _fmu(self):
        from lic.master import CoSimulation
        s = self.scenario
        cosim = CoSimulation(self.paths["controller"], self.paths["plant"],
                             controller_name=f"profile-{os.getpid()}", algorithm=s.master)
        self._closers.append(cosim.close)
        heights = s.contact_heights()
        state = {"k": 0}

        def run():
            k = state["k"]
            cosim.run_trial(s, k, heights[k % len(heights)])
            state["k"] = k + 1
        return run

    def _slave_objects(self, classes):
        """Slave objects built as the native layer builds them, initialised for a trial."""
        from lic.master import controller_parameters, plant_parameters
        s = self.scenario
        values = {"controller": controller_parameters(s, s.learning),
                  "plant": plant_parameters(s, s.contact_heights()[0])}
        slaves = {}
        for role, cls in classes.items():
            slave = cls(instance_name=f"profile-{role}-{os.getpid()}", resources=None,
                        logger=None, visible=False)
            slave.log_verbatim = True
            by_name = {v.name: v for v in slave.vars.values()}
            for name, value in values[role].items():
                if name in by_name and by_name[name].setter is not None:
                    by_name[name].setter(value)
            slave.setup_experiment(0.0, s.grid.duration, None)
            slave.enter_initialization_mode()
            slave.exit_initialization_mode()
            slaves[role] = slave
        return slaves

    def _drive(self, classes):
        """One trial of the slaves as the native layer drives them while stepping: the values
        the master exchanges copied between the cells the slaves share (fmu_common.shared),
        ``do_step`` called from Python, the plant's ``Xddot`` computed by its core (in the
        FMU the layer calls the same compiled ``acc``)."""
        s = self.scenario
        n, h = s.grid.samples, s.grid.step_size

        def cells(slave, signals):
            by_vr = {vr: (a, k) for vr, a, k, _ in slave.fmi_shared_reals().entries}
            by_name = {v.name: vr for vr, v in slave.vars.items()}
            return [by_vr[by_name[f"{sig}[{i}]"]] for sig in signals for i in (1, 2, 3)]

        def run():
            slaves = self._slave_objects(classes)   # a fresh trial (fmi2Reset)
            c, p = slaves["controller"], slaves["plant"]
            measured = list(zip(cells(p, ("X", "Xdot", "F")), cells(c, ("X", "Xdot", "F"))))
            torque = list(zip(cells(c, ("T",)), cells(p, ("T",))))
            outputs = cells(c, ("T", "z", "m"))
            core = getattr(p, "core", None)
            stale = None if core is None else (p._buffer, 31)
            acceleration = (lambda: core.acceleration) if core is not None else (lambda: None)
            cd, pd = c.do_step, p.do_step
            for j in range(n):
                t = j * h
                for (a, i), (b, k) in measured:      # plant get, controller set
                    b[k] = a[i]
                cd(t, h)
                [a[i] for a, i in outputs]           # controller get
                for (a, i), (b, k) in torque:        # plant set (T invalidates Xddot)
                    if b[k] != a[i]:
                        b[k] = a[i]
                        if stale is not None:
                            stale[0][stale[1]] = 1.0
                acceleration()                       # plant get Xddot
                pd(t, h)
        return run

    def _slaves(self):
        sys.path[:0] = [str(ROOT / "fmu_src"), str(ROOT / "plant")]
        from LearningImpedanceController import LearningImpedanceController
        from ScaraPlant import ScaraPlant
        return self._drive({"controller": LearningImpedanceController, "plant": ScaraPlant})

    def _bare_slaves(self):
        sys.path[:0] = [str(ROOT / "benchmarks" / "bare_fmu")]
        from BareController import BareController
        from BarePlant import BarePlant
        return self._drive({"controller": BareController, "plant": BarePlant})

    def _controller(self):
        from lic_controller.memory import MemoryStore
        from lic.reference_run import make_controller
        rec = self.recorded()
        x, xd, f = rec.X.tolist(), rec.Xdot.tolist(), rec.F.tolist()
        n = self.scenario.grid.samples

        def run():
            ctrl = make_controller(self.scenario, store=MemoryStore(), key="profile")
            step = ctrl.step_lists
            for j in range(n):
                step(x[j], xd[j], f[j])
        return run

    def _plant(self):
        from scara_plant.plant import ScaraPlant
        s = self.scenario
        rec = self.recorded()
        torques = rec.T.tolist()
        n, h = s.grid.samples, s.grid.step_size
        env = s.environment_for(s.contact_heights()[0])

        def run():
            core = ScaraPlant(s.robot, env, s.trajectory.initial_position())
            for j in range(n):
                core.set_torque(torques[j])
                core.step(h)
                core.acceleration_at_start
        return run

    def _kernels(self):
        from lic_controller import step_kernel
        from lic_controller.memory import MemoryStore
        from lic.reference_run import make_controller
        from scara_plant.kernels import LAYOUT
        from scara_plant.plant import ScaraPlant
        s = self.scenario
        rec = self.recorded()
        inputs = [(rec.X[j].tolist(), rec.Xdot[j].tolist(), rec.F[j].tolist()) for j in range(len(rec.X))]
        torques = rec.T.tolist()
        n, h = s.grid.samples, s.grid.step_size
        env = s.environment_for(s.contact_heights()[0])
        at = {b: step_kernel.offset(b, 3) for b in ("X", "Xdot", "F")}
        tau, stale = LAYOUT["tau"], LAYOUT["stale"]

        def run():
            ctrl = make_controller(s, store=MemoryStore(), key="profile-kernels")
            core = ScaraPlant(s.robot, env, s.trajectory.initial_position())
            core.step(h)                       # h in the buffer
            core.reset(s.trajectory.initial_position())
            core._buf[14] = h
            cb, cf, ca = ctrl.buffer, ctrl._step_function, ctrl._step_arrays
            pb, pf, pa = core.buffer, core._step, core._arg
            ox, ov, of = at["X"], at["Xdot"], at["F"]
            for j in range(n):
                x, v, f = inputs[j]
                cb[ox], cb[ox + 1], cb[ox + 2] = x
                cb[ov], cb[ov + 1], cb[ov + 2] = v
                cb[of], cb[of + 1], cb[of + 2] = f
                cf(ca)
                pb[tau], pb[tau + 1], pb[tau + 2] = torques[j]
                pb[stale] = 1.0
                pf(pa)
        return run

    def _in_process(self):
        from lic_controller.memory import MemoryStore
        from lic.reference_run import make_controller, run_trial_in_process
        s = self.scenario
        ctrl = make_controller(s, store=MemoryStore(), key="profile-in-process")
        heights = s.contact_heights()
        state = {"k": 0}

        def run():
            k = state["k"]
            if k:
                ctrl.next_trial()
            run_trial_in_process(s, ctrl, k, heights[k % len(heights)])
            state["k"] = k + 1
        return run

    def close(self):
        for close in self._closers:
            close()


def time_parts(parts, reps: int, build_dir: Path) -> dict:
    """Thread CPU time per sample [us] of each part, interleaved, one warm-up each."""
    p = _Parts(build_dir)
    n = p.scenario.grid.samples
    runs = {name: p.make(name) for name in parts}
    times = {name: [] for name in parts}
    try:
        for run in runs.values():
            run()
        for _ in range(reps):
            for name, run in runs.items():
                start = time.thread_time()
                run()
                times[name].append((time.thread_time() - start) / n * 1e6)
    finally:
        p.close()
    return {name: {"min_us": min(t), "median_us": statistics.median(t), "runs_us": t}
            for name, t in times.items()}


def _instructions(part: str, reps: int, build_dir: Path, tmp: Path) -> int:
    out = tmp / f"cg.{part}.{reps}"
    cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable,
           __file__, "--run-one", part, "--reps", str(reps), "--build-dir", str(build_dir)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
    for line in proc.stderr.splitlines():
        if "Collected :" in line:
            return int(line.split(":")[-1].strip().replace(",", ""))
    raise RuntimeError(f"no instruction count in callgrind's output:\n{proc.stderr[-2000:]}")


def instruction_parts(parts, build_dir: Path) -> dict:
    """Instructions per trial of each part (callgrind; two processes per part)."""
    from floor import build_bare_pair
    from lic.build import build_fmus
    build_fmus(build_dir)                      # built here, not inside a measured child
    build_bare_pair(build_dir / "bare", native=True)
    out = {}
    with tempfile.TemporaryDirectory(prefix="lic-profile-") as tmp:
        for part in parts:
            base = _instructions(part, 0, build_dir, Path(tmp))
            two = _instructions(part, 2, build_dir, Path(tmp))
            out[part] = {"instructions_per_trial": (two - base) / 2}
            print(f"  {part:12s} {out[part]['instructions_per_trial'] / 1e6:8.1f} M instructions "
                  f"per trial", flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default=",".join(PARTS), help=f"comma-separated, of {', '.join(PARTS)}")
    ap.add_argument("--reps", type=int, default=11)
    ap.add_argument("--callgrind", action="store_true", help="count instructions instead of time")
    ap.add_argument("--build-dir", default=str(ROOT / "build"))
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--run-one", metavar="PART", help=argparse.SUPPRESS)  # a callgrind child
    args = ap.parse_args(argv)
    build_dir = Path(args.build_dir)
    if args.run_one:
        p = _Parts(build_dir)
        run = p.make(args.run_one)
        for _ in range(args.reps + 1):
            run()
        p.close()
        return 0
    parts = [x.strip() for x in args.parts.split(",") if x.strip()]
    unknown = set(parts) - set(PARTS)
    if unknown:
        ap.error(f"unknown parts {sorted(unknown)}; choose from {', '.join(PARTS)}")
    load = [os.getloadavg()[0]]
    if args.callgrind:
        result = instruction_parts(parts, build_dir)
        n = 3600
        print(f"{'part':14s} {'M instr/trial':>14s} {'k instr/step':>13s}")
        for part, r in result.items():
            print(f"{part:14s} {r['instructions_per_trial'] / 1e6:14.1f} "
                  f"{r['instructions_per_trial'] / n / 1e3:13.1f}")
    else:
        result = time_parts(parts, args.reps, build_dir)
        print(f"{'part':14s} {'min us/step':>12s} {'median':>8s}  (thread CPU time, {args.reps} runs)")
        for part, r in result.items():
            print(f"{part:14s} {r['min_us']:12.2f} {r['median_us']:8.2f}")
    load.append(os.getloadavg()[0])
    print(f"load average (1 min) before / after: {load[0]:.2f} / {load[1]:.2f} "
          f"({os.cpu_count()} CPUs)")
    if args.json:
        Path(args.json).write_text(json.dumps({"parts": result, "load_average": load}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
