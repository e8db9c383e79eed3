"""Orchestrator of the learning impedance controller FMU and the SCARA plant FMU.

* :mod:`lic.scenario`          -- the scenario as data (the paper's experiment is the default)
* :mod:`lic.build`             -- building the two FMUs with pythonfmu
* :mod:`lic.master`            -- the fmpy co-simulation master (Gauss-Seidel or Jacobi)
* :mod:`lic.reference_run`     -- the same trials stepped on the cores without FMI
* :mod:`lic.metrics`           -- impedance error (36), trajectory error, contact force
* :mod:`lic.experiment`        -- repeated trials of a scenario (the Python API of ``lic run``)
* :mod:`lic.results`           -- summary.json and time series on disk
* :mod:`lic.plots`             -- the paper's figures
* :mod:`lic.cli`               -- the ``lic`` command
"""
__version__ = "0.1.0"
