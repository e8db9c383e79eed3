"""Orchestrator of the learning impedance controller FMU and the SCARA plant FMU.

Layers, lowest first (each imports only the ones below; docs/architecture.md):

* :mod:`lic.scenario`          -- the scenario as data (the paper's experiment is the default)
* :mod:`lic.trial`             -- what a trial records; the measurement noise both engines add
* :mod:`lic.metrics`           -- impedance error (36), trajectory error, contact force
* :mod:`lic.build`             -- building the two FMUs with pythonfmu
* :mod:`lic.master`            -- the fmpy co-simulation master (its orderings as data)
* :mod:`lic.reference_run`     -- the same trials stepped on the cores without FMI
* :mod:`lic.engines`           -- either of the two behind one interface
* :mod:`lic.results`           -- the results folder: written, read, resumed
* :mod:`lic.plots`             -- the paper's figures, drawn from a results folder
* :mod:`lic.experiment`        -- repeated trials of a scenario (the Python API of ``lic run``)
* :mod:`lic.cli`, :mod:`lic.commands` -- the ``lic`` command

Beside them: :mod:`lic.analysis` (linear-analysis checks, on the scenario and the cores
only) and :mod:`lic.sweep` (sweeps of whole runs on a Dask cluster, over
:mod:`lic.experiment`); :mod:`lic.ssp` (the system as an SSP file), :mod:`lic.lazy` and
:mod:`lic.host_path` (helpers).
"""
__version__ = "0.1.0"
