"""The two engines a learning run steps its trials on, behind one interface.

* :class:`FmuEngine` -- the controller and plant FMUs through fmpy (:class:`lic.master.CoSimulation`);
  the controller FMU keeps its learned profile ``m_k`` (14) in the process's
  :data:`lic_controller.memory.default_store` under its instance name;
* :class:`InProcessEngine` -- the same cores stepped without FMI (:mod:`lic.reference_run`),
  with a private :class:`~lic_controller.memory.MemoryStore`.

Both run one trial at a time (:meth:`run_trial`), the controller committing the trial to its
memory at the trial's last sample; a trial stopped by the controller (a bad signal, the
divergence bound) or by an FMU's error raises :class:`TrialStopped` and commits nothing.
:mod:`lic.experiment` drives them.
"""
from __future__ import annotations

import os

from .scenario import Scenario
from .trial import TrialRecord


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
        Where the FMUs are built (:func:`lic.build.build_fmus`).
    accept_other_gains : bool
        Go on from a memory learned with other gains or another Q-filter (the controller's
        parameter of that name; ``lic run --force``).
    """

    name = "fmu"

    def __init__(self, scenario: Scenario, name: str, memory_file: str = "",
                 build_dir: str | os.PathLike = "build", accept_other_gains: bool = False):
        from lic_controller.memory import default_store

        self.scenario, self.key, self.memory_file = scenario, name, memory_file
        self.build_dir = build_dir
        self.accept_other_gains = bool(accept_other_gains)
        self.store = default_store   # the FMU instance finds its profile here by name
        self.cosim = None

    def __enter__(self):
        from .build import build_fmus
        from .master import CoSimulation

        paths = build_fmus(self.build_dir)
        cosim = CoSimulation(paths["controller"], paths["plant"], controller_name=self.key,
                             algorithm=self.scenario.master, memory_file=self.memory_file,
                             accept_other_gains=self.accept_other_gains)
        try:
            # the controller's error messages (bad signal, divergence) reach the logger
            cosim.controller.slave.setDebugLogging(True, [])
        except BaseException:
            cosim.close()
            raise
        self.cosim = cosim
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
        return self

    def run_trial(self, k: int, contact_height: float, learning: bool) -> tuple[TrialRecord, int]:
        """Trial ``k``: its record and the number of samples whose torque was saturated."""
        from lic_controller.controller import SignalError

        from .reference_run import make_controller, run_trial_in_process

        if self.controller is None:
            self.controller = make_controller(self.scenario, store=self.store, key=self.key,
                                              memory_file=self.memory_file, learning=learning,
                                              accept_other_gains=self.accept_other_gains)
        else:
            self.controller.learning = learning
            self.controller.next_trial()
        try:
            rec = run_trial_in_process(self.scenario, self.controller, k, contact_height)
        except SignalError as exc:
            raise TrialStopped(exc) from None
        return rec, self.controller.saturated_samples

    def __exit__(self, *exc):
        pass

    def release(self) -> None:
        """Release the memory file's lock (the profile stays in the private store)."""
        self.store.release(self.key)


ENGINES = {FmuEngine.name: FmuEngine, InProcessEngine.name: InProcessEngine}
"""The engines by the name ``lic run --engine`` takes."""
