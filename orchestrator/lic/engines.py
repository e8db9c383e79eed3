"""The two engines a learning run steps its trials on, behind one interface.

* :class:`FmuEngine` -- the controller and plant FMUs through fmpy (:class:`lic.master.CoSimulation`);
  the controller FMU keeps its learned profile ``m_k`` (14) in the process's
  :data:`lic_controller.memory.default_store` under its instance name;
* :class:`InProcessEngine` -- the same cores stepped without FMI (:mod:`lic.reference_run`),
  with a private :class:`~lic_controller.memory.MemoryStore`.

Both run one trial at a time (:meth:`run_trial`), the controller committing the trial to its
memory at the trial's last sample; a trial stopped by the controller (a bad signal, the
divergence bound, a memory file that cannot be written) or by an FMU's error raises
:class:`TrialStopped` and commits nothing. :mod:`lic.experiment` drives them.

Interrupts. :class:`SafeInterrupts` turns SIGINT and SIGTERM during a run into
:class:`RunInterrupted`, raised only where nothing is left half-done: never inside an FMU's
code (the exception would end that FMI call with ``fmi2Error`` -- which the master then
reports as the FMU's fault, not as an interrupt), never inside a commit to the memory
file, never inside a step that writes the results folder. A signal that lands in such a
place is acted on as soon as the code returns (re-delivered every few milliseconds); one
that lands after the trial's commit lets that trial be recorded first. Each engine says
which code it must not interrupt (:meth:`FmuEngine.unsafe`).
"""
from __future__ import annotations

from contextlib import contextmanager, nullcontext
import inspect
import os
import signal
import threading

from .scenario import Scenario
from .trial import TrialRecord

INTERRUPT_SIGNALS = (signal.SIGINT, signal.SIGTERM)
REDELIVER_S = 0.002
"""A signal deferred out of an FMU's code is looked at again after this long [s]."""


class RunInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a run at a safe point (:class:`SafeInterrupts`).

    Attributes
    ----------
    signum : int
    trial : int or None
        The trial that was running (not committed), or ``None`` between trials.
    """

    def __init__(self, signum: int, trial: int | None = None):
        super().__init__(signal.Signals(signum).name)
        self.signum, self.trial = int(signum), trial

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signum).name

    @property
    def exit_status(self) -> int:
        """``128 + signum``: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum


def _memory_code() -> tuple:
    """The code of a commit to the memory file (the cores', both engines)."""
    from lic_controller import memory
    from lic_controller.controller import LearningImpedanceController

    return (os.path.dirname(memory.__file__) + os.sep + "memory.py",), \
        (LearningImpedanceController._complete_trial.__code__,)


def _in_code(frame, prefixes: tuple, codes: tuple = ()) -> bool:
    """Whether ``frame`` or one of its callers runs code from ``prefixes`` (file names) or
    one of ``codes``."""
    while frame is not None:
        code = frame.f_code
        if code in codes or code.co_filename.startswith(prefixes):
            return True
        frame = frame.f_back
    return False


class SafeInterrupts:
    """SIGINT and SIGTERM during a run, raised as :class:`RunInterrupted` at safe points.

    A ``with`` block installs the handlers (in the main thread only; elsewhere it does
    nothing) and restores the previous ones. Inside it:

    * :meth:`hold` -- a block that writes files: a signal waits for its end;
    * :meth:`trial` -- a trial on the engine: a signal stops it at once, except inside the
      engine's :meth:`unsafe` code (re-delivered every :data:`REDELIVER_S`) or after the
      trial was committed (then it waits for the trial's record, a :meth:`hold`).

    Parameters
    ----------
    engine : FmuEngine or InProcessEngine
        Says which code is unsafe to interrupt and how many trials are committed.
    """

    def __init__(self, engine):
        self.engine = engine
        engine.interrupts = self
        self.pending: int | None = None
        self.raised = False
        self._holding = 0
        self._trial = None          # (index, committed trials before it) while one runs
        self._previous = {}

    # -- installing ---------------------------------------------------------------------
    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for signum in INTERRUPT_SIGNALS + (signal.SIGALRM,):
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc):
        if self._previous:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            for signum, handler in self._previous.items():
                signal.signal(signum, handler)
            self._previous = {}

    # -- the blocks ---------------------------------------------------------------------
    @contextmanager
    def hold(self, raise_pending: bool = True):
        """Signals wait until the block ends; then the pending one is raised (unless
        ``raise_pending`` is false: the block finishes the run anyway)."""
        self._holding += 1
        try:
            yield
        finally:
            self._holding -= 1
        if self._holding == 0 and self.pending is not None and raise_pending and not self.raised:
            self._raise(self.pending)

    def start_trial(self, k: int) -> None:
        """Trial ``k`` starts on the engine (until :meth:`end_trial`)."""
        self._trial = (int(k), self.engine.committed_trials())

    def end_trial(self) -> None:
        self._trial = None

    def _raise(self, signum: int):
        self.raised = True
        raise RunInterrupted(signum, None if self._trial is None else self._trial[0])

    # -- the handler --------------------------------------------------------------------
    def _handle(self, signum, frame):
        if signum == signal.SIGALRM:
            if self.pending is None:
                return
            signum = self.pending
        elif self.pending is None:
            self.pending = signum
        if self.raised or self._holding:
            return                  # already stopping, or a file is being written
        if self._trial is not None and self.engine.committed_trials() > self._trial[1]:
            return                  # the trial is committed: its record raises it (hold)
        try:
            unsafe = self.engine.unsafe(frame)
        except Exception:    # noqa: BLE001 - a handler raises nothing but the interrupt
            unsafe = True
        if unsafe:
            signal.setitimer(signal.ITIMER_REAL, REDELIVER_S)
            return
        self._raise(signum)


def hold_signals_to_exit() -> None:
    """A run is over and its files are complete: from here to the process's exit SIGINT and
    SIGTERM stay pending (then die with it), so a signal in these last moments neither turns
    a finished run into an "interrupted" one nor kills the process with the signal's status
    while the interpreter shuts down (when Python has put the default handlers back).
    :func:`restore_signal_mask` undoes it for a caller that goes on (``lic.cli.main(argv)``)."""
    global _mask_before_hold
    if threading.current_thread() is threading.main_thread() and _mask_before_hold is None:
        _mask_before_hold = signal.pthread_sigmask(signal.SIG_BLOCK,
                                                   {signal.SIGINT, signal.SIGTERM})


_mask_before_hold = None


def restore_signal_mask() -> None:
    """Undo :func:`hold_signals_to_exit`: the signal mask as it was before."""
    global _mask_before_hold
    if _mask_before_hold is not None and threading.current_thread() is threading.main_thread():
        signal.pthread_sigmask(signal.SIG_SETMASK, _mask_before_hold)
        _mask_before_hold = None


class TrialStopped(Exception):
    """A trial was stopped and not committed; ``cause`` is the engine's error."""

    def __init__(self, cause: Exception):
        super().__init__(str(cause))
        self.cause = cause

    def failure(self, trial: int) -> dict:
        """``{"trial", "kind", "reason"}``: ``kind`` is ``"diverged"`` (the divergence bound)
        or ``"fault"``."""
        from lic_controller.controller import DivergenceError

        text = str(self.cause)
        kind = "diverged" if isinstance(self.cause, DivergenceError) or "diverged at sample" in text \
            else "fault"
        return {"trial": int(trial), "kind": kind, "reason": text}


def _check_plant(scenario: Scenario) -> None:
    """A robot scenario's plant checked against its model before any trial
    (:func:`lic.robots.check_plant`); nothing to do for the SCARA (its scenario says all)."""
    if scenario.plant == "robot":
        from .robots import check_plant
        check_plant(scenario)


class FmuEngine:
    """Trials through the two FMUs (built into ``build_dir`` when their sources changed).

    Parameters
    ----------
    scenario : Scenario
    name : str
        The controller's instance name: its memory key.
    memory_file : str
        Controller memory file ("" for none).
    build_dir : path
        Where the FMUs are built (:func:`lic.build.build_for`: the scenario's controller and
        plant).
    accept_other_gains : bool
        Go on from a memory learned with other gains or another Q-filter (the controller's
        parameter of that name; ``lic run --force``).
    fmi_version : {2, 3}
        Which FMUs: FMI 2.0 (default) or FMI 3.0 (the same cores and mapping; the same
        results bit for bit).
    """

    name = "fmu"

    def __init__(self, scenario: Scenario, name: str, memory_file: str = "",
                 build_dir: str | os.PathLike = "build", accept_other_gains: bool = False,
                 fmi_version: int = 2):
        from lic_controller.memory import default_store

        self.scenario, self.key, self.memory_file = scenario, name, memory_file
        self.build_dir = build_dir
        self.accept_other_gains = bool(accept_other_gains)
        self.fmi_version = fmi_version
        self.store = default_store   # the FMU instance finds its profile here by name
        self.cosim = None
        self._fmi_code = _fmi_code()
        self._unsafe = None
        self.interrupts = None       # set by SafeInterrupts

    def __enter__(self):
        """Build the scenario's FMUs (if their sources changed; interruptible), then
        instantiate them (a signal waits until both are made, so that none is left half-made)."""
        from .build import build_for
        from .master import CoSimulation

        _check_plant(self.scenario)
        paths = build_for(self.scenario, self.build_dir, fmi_version=self.fmi_version)
        try:
            with self.interrupts.hold() if self.interrupts is not None else nullcontext():
                self.cosim = CoSimulation(paths["controller"], paths["plant"],
                                          controller_name=self.key,
                                          algorithm=self.scenario.master,
                                          memory_file=self.memory_file,
                                          accept_other_gains=self.accept_other_gains)
                self._unsafe = None       # now with the slaves' files
                # the controller's error messages (bad signal, divergence) reach the logger
                self.cosim.controller.slave.setDebugLogging(True, [])
        except BaseException:
            self.__exit__()
            raise
        return self

    def run_trial(self, k: int, contact_height: float, learning: bool) -> tuple[TrialRecord, int]:
        """Trial ``k``: its record and the number of samples whose torque was saturated."""
        from .master import CoSimulationError

        try:
            rec = self.cosim.run_trial(self.scenario, k, contact_height, learning=learning)
        except CoSimulationError as exc:
            raise TrialStopped(exc) from None
        saturated = self.cosim.controller.get_integer("saturated_samples")
        del self.cosim.logger.messages[:-20]
        return rec, saturated

    def __exit__(self, *exc):
        if self.cosim is not None:
            self.cosim.close()
            self.cosim = None

    def release(self) -> None:
        """The instance is gone: forget its profile here and release the memory file's lock."""
        self.store.forget(self.key)

    def committed_trials(self) -> int:
        """The trials the controller's memory holds now."""
        profile = self.store.peek(self.key)
        return 0 if profile is None else profile.trials

    def unsafe(self, frame) -> bool:
        """Whether ``frame`` may run inside an FMI call, where no exception may be raised.

        Unsafe: a frame of an FMU's Python code (the slaves, pythonfmu, the FMI plumbing,
        the FMU loader) or of a commit is on the stack; or a frame of the master or fmpy is
        (an FMI call may be under way) and the innermost frame is not the master's or
        fmpy's own code (the FMU may have called back into Python: an import, a log
        message). Safe otherwise: between FMI calls, or outside the co-simulation (building
        the FMUs can be interrupted at once).
        """
        if self._unsafe is None:
            prefixes, codes, host, lic_dir, log_code, slave_bases = self._fmi_code
            prefixes += tuple(os.path.dirname(inspect.getfile(cls)) + os.sep
                              for base in slave_bases for cls in _subclasses(base))
            self._unsafe = (prefixes, codes, host, lic_dir, log_code)
        prefixes, codes, host, lic_dir, log_code = self._unsafe
        if _in_code(frame, prefixes, codes):
            return True
        if not _in_code(frame, host):
            return False
        code = frame.f_code
        return code is log_code or not code.co_filename.startswith(host + (lic_dir,))


def _fmi_code() -> tuple:
    """What :meth:`FmuEngine.unsafe` looks for (imported here, not in a signal handler)."""
    import fmpy
    import fmu_common
    import pythonfmu
    import pythonfmu3
    from pythonfmu3.fmi3slave import Fmi3SlaveBase

    from . import master

    prefixes, codes = _memory_code()
    prefixes += (os.path.dirname(pythonfmu.__file__) + os.sep,
                 os.path.dirname(pythonfmu3.__file__) + os.sep,
                 os.path.dirname(fmu_common.__file__) + os.sep, "<lic ", "<fmu_common")
    host = (os.path.dirname(fmpy.__file__) + os.sep, master.__file__)
    return (prefixes, codes, host, os.path.dirname(__file__) + os.sep,
            master._LogRouter._log.__code__, (pythonfmu.Fmi2Slave, Fmi3SlaveBase))


def _subclasses(cls) -> set:
    out = set()
    for sub in cls.__subclasses__():
        out |= {sub} | _subclasses(sub)
    return out


class InProcessEngine:
    """Trials on the cores without FMI (:func:`lic.reference_run.run_trial_in_process`).

    Parameters are those of :class:`FmuEngine` (no ``build_dir``).
    """

    name = "in-process"

    def __init__(self, scenario: Scenario, name: str, memory_file: str = "",
                 accept_other_gains: bool = False):
        from lic_controller.memory import MemoryStore

        self.scenario, self.key, self.memory_file = scenario, name, memory_file
        self.accept_other_gains = bool(accept_other_gains)
        self.store = MemoryStore()
        self.controller = None

    def __enter__(self):
        _check_plant(self.scenario)
        return self

    def run_trial(self, k: int, contact_height: float, learning: bool) -> tuple[TrialRecord, int]:
        """Trial ``k``: its record and the number of samples whose torque was saturated."""
        from lic_controller.controller import SignalError
        from lic_controller.memory import MemoryFileError

        from .reference_run import make_controller, run_trial_in_process

        if self.controller is None:
            self.controller = make_controller(self.scenario, store=self.store, key=self.key,
                                              memory_file=self.memory_file, learning=learning,
                                              accept_other_gains=self.accept_other_gains)
        else:
            self.controller.learning = learning
            self.controller.next_trial()
        stops = (SignalError,)
        if self.scenario.plant == "robot":        # the plant refused a step (a singularity)
            from .robots import PLANT_ERRORS
            stops += PLANT_ERRORS
        try:
            rec = run_trial_in_process(self.scenario, self.controller, k, contact_height)
        except stops as exc:
            raise TrialStopped(exc) from None
        except (MemoryFileError, OSError) as exc:   # as the controller FMU: not committed
            raise TrialStopped(RuntimeError(f"the trial's end could not be committed: {exc}")) \
                from None
        except (ArithmeticError, ValueError) as exc:   # as the plant FMU: its step failed
            raise TrialStopped(RuntimeError(f"plant: step of trial {k} failed "
                                            f"({type(exc).__name__}: {exc})")) from None
        return rec, self.controller.saturated_samples

    def __exit__(self, *exc):
        pass

    def release(self) -> None:
        """Release the memory file's lock (the profile stays in the private store)."""
        self.store.release(self.key)

    def committed_trials(self) -> int:
        """The trials the controller's memory holds now."""
        profile = self.store.peek(self.key)
        return 0 if profile is None else profile.trials

    def unsafe(self, frame) -> bool:
        """Whether ``frame`` runs inside a commit to the memory (the cores' code elsewhere
        may be interrupted: the trial is dropped whole)."""
        return _in_code(frame, *_memory_code())


ENGINES = {FmuEngine.name: FmuEngine, InProcessEngine.name: InProcessEngine}
"""The engines by the name ``lic run --engine`` takes."""
