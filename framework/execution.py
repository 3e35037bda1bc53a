"""Executors of independent work units: serial, a local process pool, Dask.

Every executor yields results *in the order of the units*, so the rows a
run writes (and their ids) do not depend on the executor; each unit is a
pure function of its seed, so the packings are bit-for-bit the same
serially or in parallel.

The process and Dask executors also offer ``shared()``: one pool for several
maps at once, which a pipeline uses to run stages that do not read each
other side by side (:func:`framework.experiments.run_stages`); the serial
executor has none, and runs stages one after another.
"""
from __future__ import annotations

import heapq
import itertools
import os
import sys
import threading
import time
from collections import deque
from contextlib import contextmanager
from concurrent.futures import CancelledError, Future, ProcessPoolExecutor
from typing import Callable, Iterable, Iterator


#: how a pipeline runs its stages (framework.experiments.run_stages; families run --stages)
STAGE_MODES = ("concurrent", "sequential")


class SerialExecutor:
    name = "serial"

    def map(self, fn: Callable, kind: str, cfg_json: str, units: Iterable) -> Iterator:
        for u in units:
            yield fn(kind, cfg_json, u)


def _windowed(submit, units, window: int):
    """Results of ``submit(unit).result()`` in the order of ``units``, keeping at
    most ``window`` units in flight. ``units`` is consumed lazily: the run
    claims a unit only when a worker is about to take it, so concurrent runs
    on one database share the work."""
    pending = deque()
    units = iter(units)
    try:
        for u in units:
            pending.append(submit(u))
            if len(pending) >= window:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:
        for f in pending:
            f.cancel()


def _watch_parent(parent: int, every: float = 1.0) -> None:
    """Pool-worker initializer: exit when the parent process dies (a killed
    ``families run`` must not leave orphans computing)."""
    import threading

    def watch():
        while True:
            time.sleep(every)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="families-parent-watch", daemon=True).start()


class _Pool:
    """What :meth:`ProcessExecutor.shared` and :meth:`DaskExecutor.shared`
    hand out: ``map`` like the executor's, on one pool or client that several
    maps use at once (the stages of a pipeline that run side by side, each
    from its own thread), and ``at(priority)``, a view whose ``map`` hands its
    units out before those of maps with a larger number.

    Order.  The stages side by side each keep ``window`` units claimed and
    submitted; served first come, first served, a stage that others wait for
    could queue behind many long units of stages nobody waits for (in the
    full paper run of 61bbb8e, the 20 half-second units of the N = 6 count
    that the spring network reads waited 12 minutes behind the ensembles').
    With ``slots`` (the process pool: its number of workers) at most that many
    units are in the pool at once and the others wait here, in a heap by
    (priority, order of submission); each finished unit sends out the first
    of the heap.  A unit that runs is never preempted: the first units to
    reach the pool take the free slots, whatever stage they come from.
    Without ``slots`` (Dask) the priority goes to the backend:
    ``submit(fn, *args, priority=p)``, whose scheduler orders its own queue.
    The order changes when a unit runs, never what it computes."""

    def __init__(self, submit: Callable, window: int, slots: int | None = None):
        self.submit, self.window, self.slots = submit, window, slots
        self._lock = threading.Lock()
        self._waiting: list = []          # heap of (priority, sequence, proxy future, fn, args)
        self._sequence = itertools.count()
        self._busy = 0

    def at(self, priority: int) -> "_Prioritised":
        return _Prioritised(self, priority)

    def map(self, fn, kind, cfg_json, units, priority: int = 0):
        yield from _windowed(lambda u: self._send(priority, fn, (kind, cfg_json, u)), units, self.window)

    def _send(self, priority: int, fn, args):
        if self.slots is None:
            return self.submit(fn, *args, priority=priority)
        proxy = Future()
        with self._lock:
            heapq.heappush(self._waiting, (priority, next(self._sequence), proxy, fn, args))
        self._dispatch()
        return proxy

    def _dispatch(self) -> None:
        """Send waiting units to the pool while it has free slots; called on
        every submission and from every finished unit's callback."""
        while True:
            with self._lock:
                if self._busy >= self.slots or not self._waiting:
                    return
                priority, _, proxy, fn, args = heapq.heappop(self._waiting)
                if not proxy.set_running_or_notify_cancel():
                    continue                      # cancelled while it waited (_windowed's cleanup)
                self._busy += 1
            try:
                inner = self.submit(fn, *args)
            except BaseException as exc:          # e.g. the pool is shutting down
                with self._lock:
                    self._busy -= 1
                proxy.set_exception(exc)
                continue
            inner.add_done_callback(lambda done, proxy=proxy: self._finished(proxy, done))

    def _finished(self, proxy: Future, done) -> None:
        with self._lock:
            self._busy -= 1
        if done.cancelled():
            proxy.set_exception(CancelledError())
        elif done.exception() is not None:
            proxy.set_exception(done.exception())
        else:
            proxy.set_result(done.result())
        self._dispatch()


class _Prioritised:
    """``_Pool.at(priority)``: an executor-like view for one stage."""

    def __init__(self, pool: _Pool, priority: int):
        self.pool, self.priority = pool, priority

    def map(self, fn, kind, cfg_json, units):
        return self.pool.map(fn, kind, cfg_json, units, priority=self.priority)


class ProcessExecutor:
    """A local pool of worker processes (``--workers N``)."""

    name = "process"

    def __init__(self, workers: int | None = None):
        self.workers = workers or os.cpu_count() or 1

    @contextmanager
    def shared(self):
        """One pool of worker processes for every ``map`` inside the block."""
        # Every unit goes to the pool, the first too: running one here first (to
        # compile once) left a worker idle for the whole of the first unit, the
        # longest one when kinds hand out the longest first (ExperimentKind.schedule).
        # Kernels load from numba's cache and framework/jit.py's; on a cold cache
        # the workers compile side by side once, and both caches write atomically.
        # numba threads would oversubscribe the cores the pool already uses
        os.environ.setdefault("NUMBA_NUM_THREADS", "1")
        pool = ProcessPoolExecutor(max_workers=self.workers, initializer=_watch_parent, initargs=(os.getpid(),))
        try:
            yield _Pool(pool.submit, 2 * self.workers, slots=self.workers)
        except BaseException:
            # interrupted or failed: the units queued by every map (the stages side by
            # side each keep a window in flight) are dropped, only those running finish
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        pool.shutdown(wait=True)

    def map(self, fn, kind, cfg_json, units):
        with self.shared() as pool:
            yield from pool.map(fn, kind, cfg_json, units)


class DaskExecutor:
    """Work units on a Dask distributed cluster (``--scheduler ADDRESS``), or
    a local cluster when no address is given.  Needs the ``dask`` extra."""

    name = "dask"

    def __init__(self, scheduler: str | None = None, workers: int | None = None):
        self.scheduler, self.workers = scheduler, workers

    @contextmanager
    def shared(self):
        """One client (and, without ``--scheduler``, one local cluster) for
        every ``map`` inside the block."""
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise RuntimeError("the dask executor needs dask[distributed]: pip install 'frictional-families[dask]'") from None
        if self.scheduler:
            client = Client(self.scheduler)
            cluster = None
        else:
            cluster = LocalCluster(n_workers=self.workers or os.cpu_count() or 1, threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
        try:
            window = 2 * max(1, sum(client.nthreads().values()))
            # dask runs the task with the *highest* priority first
            yield _Pool(lambda fn, *args, priority=0: client.submit(fn, *args, pure=False, priority=-priority),
                        window)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()

    def map(self, fn, kind, cfg_json, units):
        with self.shared() as pool:
            yield from pool.map(fn, kind, cfg_json, units)


def make_executor(name: str = "serial", workers: int | None = None, scheduler: str | None = None):
    if name == "serial":
        return SerialExecutor()
    if name == "process":
        return ProcessExecutor(workers)
    if name == "dask":
        return DaskExecutor(scheduler, workers)
    raise ValueError(f"unknown executor {name!r}; accepted: serial, process, dask")


class _NoBar:
    n = 0

    def update(self, n=1):
        self.n += n

    def close(self):
        pass


def progress_bar(total: int, initial: int = 0, desc: str = "", enabled: bool = True):
    """A tqdm bar on stderr (units done / total), or nothing."""
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="unit", file=sys.stderr, dynamic_ncols=True)
