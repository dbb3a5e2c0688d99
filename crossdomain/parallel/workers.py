"""One core's share of compute threads per Dask worker: W worker processes on a machine of C
cores run their kernels on ``C // W`` threads each, not W x C threads fighting over C cores.

A worker process runs its tasks on ``nthreads`` task threads (one with ``--scheduler local``),
but the compiled kernels (:func:`crossdomain._threads.run_chunks`), OpenCV, BLAS and torch each
start a pool of their own as wide as the machine. :class:`ShareCores`, a Dask worker plugin, pins
every worker it reaches (those that join later or replace a lost one included) to its share:
its machine's cores (its CPU affinity) divided by the task threads of all workers on that machine, at least 1
(:func:`crossdomain._threads.set_kernel_threads`). Imported only where Dask runs.
"""

from __future__ import annotations

import os
from collections import Counter
from typing import Mapping

from distributed.diagnostics.plugin import WorkerPlugin


class ShareCores(WorkerPlugin):
    """Pin each worker to ``cores // task_threads[host]`` compute threads (module docstring).

    Parameters
    ----------
    task_threads : host -> task threads of all the cluster's workers on that host, when the
        plugin was registered; a host not in it (a worker that joined later) counts its own.

    Examples
    --------
    >>> plugin = ShareCores({"tcp://10.0.0.1": 4})
    >>> plugin.name, plugin.task_threads
    ('crossdomain-share-cores', {'tcp://10.0.0.1': 4})
    """

    name = "crossdomain-share-cores"

    def __init__(self, task_threads: Mapping[str, int]):
        self.task_threads = dict(task_threads)

    def setup(self, worker) -> None:
        from crossdomain._threads import available_cores, set_kernel_threads

        host = worker.address.rsplit(":", 1)[0]
        threads = self.task_threads.get(host, worker.state.nthreads)
        set_kernel_threads(share(available_cores(), threads))


def share(cores: int, task_threads: int) -> int:
    """Compute threads per task thread: ``cores // task_threads``, at least 1.

    Examples
    --------
    >>> share(16, 4), share(2, 2), share(2, 1), share(2, 3)
    (4, 1, 2, 1)
    """
    return max(1, cores // max(1, task_threads))


def register(client) -> dict[str, int]:
    """Register :class:`ShareCores` with ``client``'s workers; returns host -> task threads.

    Examples
    --------
    With a stand-in for a ``distributed.Client`` of two workers on one host and one on another:

    >>> class Client:
    ...     plugins = []
    ...     def scheduler_info(self):
    ...         return {"workers": {"tcp://10.0.0.1:4001": {"nthreads": 2}, "tcp://10.0.0.1:4002": {"nthreads": 2},
    ...                             "tcp://10.0.0.2:4001": {"nthreads": 1}}}
    ...     def register_plugin(self, plugin):
    ...         self.plugins.append(plugin)
    >>> client = Client()
    >>> register(client)
    {'tcp://10.0.0.1': 4, 'tcp://10.0.0.2': 1}
    >>> type(client.plugins[0]).__name__, client.plugins[0].task_threads["tcp://10.0.0.1"]
    ('ShareCores', 4)
    """
    info = client.scheduler_info()
    threads: Counter = Counter()
    for address, w in info.get("workers", {}).items():
        threads[address.rsplit(":", 1)[0]] += int(w.get("nthreads", 1))
    client.register_plugin(ShareCores(threads))
    return dict(threads)


__all__ = ["ShareCores", "register", "share"]
