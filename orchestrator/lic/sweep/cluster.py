"""The Dask cluster a sweep runs on: a local cluster of worker processes on loopback.

:func:`local_cluster` starts single-threaded worker processes whose ``sys.path`` holds no
FMU's resources folder (:mod:`lic.host_path`) and that do not retry a crashed run;
:func:`ignore_interrupt_plugin` keeps Ctrl-C for the client.
"""
from __future__ import annotations

import os


def local_cluster(workers: int | None = None, **kwargs):
    """A :class:`distributed.LocalCluster` of ``workers`` single-threaded worker processes
    on loopback (default: one per CPU), its dashboard on a free port. A run whose worker
    crashes is not retried (``allowed-failures = 0``): it is recorded as failed."""
    import logging

    import dask
    from distributed import LocalCluster
    n = workers or os.cpu_count() or 1
    options = dict(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                   dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)
    options.update(kwargs)
    from ..host_path import without_fmu_resources
    # the worker processes inherit sys.path: none of an FMU's resources folders (lic.host_path)
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), without_fmu_resources():
        return LocalCluster(**options)


def ignore_interrupt_plugin():
    """A worker plugin that makes the local cluster's worker processes ignore SIGINT.

    Ctrl-C reaches the whole process group; only the client should react (cancel the pending
    runs, keep the table, close the cluster), not every worker with a traceback.
    """
    from distributed import WorkerPlugin

    class IgnoreInterrupt(WorkerPlugin):
        name = "lic-ignore-sigint"

        def setup(self, worker):
            import signal
            import threading
            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)

    return IgnoreInterrupt()
