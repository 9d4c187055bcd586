"""Local (joblib) and distributed (dask.distributed) execution of independent tasks.

One function, :func:`map_tasks`, runs ``fn(item)`` for every item and returns the results
in input order, whichever backend runs them:

============================  =========================================================
``workers=1``, no scheduler   a plain loop in this process (no pool; easiest to debug)
``workers>1``, no scheduler   joblib with the ``loky`` process backend
``"local-cluster"``           a :class:`distributed.LocalCluster` of ``workers``
                              single-threaded processes, started and closed per call
an address (``"tcp://h:p"``)  an existing Dask scheduler; the client is closed after the
                              call, the cluster is left running
============================  =========================================================

Determinism: the backends give identical results only if ``fn`` is deterministic given
its item. Randomness must therefore travel *inside* the items, as seeds made up front with
:func:`spawn_seeds`, so that task ``i`` gets the same seed on every backend and with any
number of workers::

    seeds = spawn_seeds(cfg.seed, len(jobs))
    results = map_tasks(run_job, list(zip(jobs, seeds)), workers=cfg.workers)

``fn`` and the items must be picklable for the process backends (cloudpickle handles
lambdas and closures; functions defined in importable modules are sent by reference).

Warnings: loky's notice that it replaced a worker whose memory grew (not an error, and
nothing a user can act on) is filtered while a joblib pool runs; see ``_run_joblib``.

Threads: this module changes no global state. joblib's loky workers limit the BLAS/OpenMP
threads of each worker to about ``cpu_count // workers``, and Dask's nanny starts workers
with ``OMP_NUM_THREADS=1`` (``distributed.nanny.pre-spawn-environ``), so neither
oversubscribes the machine; a serial run uses whatever the caller's environment says.
"""

from __future__ import annotations

import contextlib
import numbers
import re
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

import numpy as np

from locmap.errors import ConfigError, InputError

__all__ = ["LOCAL_CLUSTER", "check_scheduler", "map_tasks", "shared_scheduler", "spawn_seeds"]

T = TypeVar("T")
R = TypeVar("R")

#: The ``scheduler`` value that starts a throw-away Dask cluster on this machine.
LOCAL_CLUSTER = "local-cluster"

_ADDRESS_SCHEMES = ("tcp://", "tls://", "inproc://", "ucx://", "ws://", "wss://")
_HOST_PORT = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):\d{1,5}$")


def spawn_seeds(seed: int | None, n: int) -> list[int]:
    """Derive ``n`` independent task seeds from one root seed.

    Uses :meth:`numpy.random.SeedSequence.spawn`, so the streams of different tasks are
    statistically independent, and task ``i`` gets the same seed whatever backend or
    number of workers runs it.

    Parameters
    ----------
    seed : int or None
        Root seed (>= 0). ``None`` draws fresh OS entropy: the seeds then differ from
        run to run.
    n : int
        Number of seeds (>= 0).

    Returns
    -------
    list of int
        ``n`` integers in ``[0, 2**32)``; pass each to ``np.random.default_rng``.

    Raises
    ------
    InputError
        ``n`` or ``seed`` is negative or not an integer.
    """
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 0:
        raise InputError(f"spawn_seeds: n must be an integer >= 0, got {n!r}")
    if seed is not None and (
        isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0
    ):
        raise InputError(f"spawn_seeds: seed must be an integer >= 0 or None, got {seed!r}")
    root = np.random.SeedSequence(None if seed is None else int(seed))
    return [int(child.generate_state(1)[0]) for child in root.spawn(int(n))]


def map_tasks(
    fn: Callable[[T], R],
    items: Iterable[T],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool | None = None,
    desc: str | None = None,
) -> list[R]:
    """Run ``fn(item)`` for every item and return the results in input order.

    Parameters
    ----------
    fn : callable
        Called once per item. Must be deterministic given its item for results to be
        the same on every backend (see :func:`spawn_seeds`), and picklable when a
        process backend runs it.
    items : iterable
        Task inputs; consumed once.
    workers : int
        Number of processes. 1 with no scheduler runs serially in this process; more
        uses joblib (loky). With ``scheduler="local-cluster"`` it is the number of Dask
        workers; with a scheduler address it is ignored (the cluster has its own).
    scheduler : str, optional
        ``None`` (local: serial or joblib), ``"local-cluster"``, or the address of a
        running Dask scheduler: ``"tcp://host:port"`` (also ``tls://``, ``inproc://``,
        ``ucx://``, ``ws://``, ``wss://``) or ``"host:port"``.
    progress : bool, optional
        Show a tqdm bar on stderr. ``None`` shows one only when stderr is a terminal.
    desc : str, optional
        Label of the progress bar.

    Returns
    -------
    list
        ``[fn(item) for item in items]``, in the order of ``items``.

    Raises
    ------
    InputError
        ``workers`` is not an integer >= 1.
    ConfigError
        ``scheduler`` is neither ``"local-cluster"`` nor an address, or no scheduler
        answers at the address.
    Exception
        The first exception raised by a task, with its original type (the remote
        traceback is attached by joblib / Dask where they can).
    """
    if isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 1:
        raise InputError(f"map_tasks: workers must be an integer >= 1, got {workers!r}")
    kind = _scheduler_kind(scheduler)
    items = list(items)
    if not items:
        return []
    if kind is None:
        if workers == 1:
            return _run_serial(fn, items, progress, desc)
        return _run_joblib(fn, items, int(workers), progress, desc)
    return _run_dask(fn, items, int(workers), scheduler, kind, progress, desc)


def check_scheduler(scheduler: Any) -> str | None:
    """Validate a ``scheduler`` value before work starts.

    Returns
    -------
    None, ``"local-cluster"`` or ``"address"``

    Raises
    ------
    ConfigError
        Neither None, :data:`LOCAL_CLUSTER` nor a Dask address.
    """
    return _scheduler_kind(scheduler)


def _scheduler_kind(scheduler: Any) -> str | None:
    """``None``, ``"local-cluster"`` or ``"address"``; anything else is a ConfigError."""
    if scheduler is None:
        return None
    if not isinstance(scheduler, str):
        raise ConfigError(
            f"scheduler must be a string or None, got {type(scheduler).__name__} {scheduler!r}"
        )
    if scheduler == LOCAL_CLUSTER:
        return LOCAL_CLUSTER
    if scheduler.startswith(_ADDRESS_SCHEMES) and len(scheduler) > scheduler.index("//") + 2:
        return "address"
    if _HOST_PORT.match(scheduler):
        return "address"
    raise ConfigError(
        f"unknown scheduler {scheduler!r}: expected None, {LOCAL_CLUSTER!r} or a Dask "
        "scheduler address such as 'tcp://host:8786' or 'host:8786'"
    )


def _progress_bar(progress: bool | None, total: int, desc: str | None):
    """A tqdm bar on stderr; ``progress=None`` leaves it to tqdm (off when not a terminal)."""
    from tqdm import tqdm

    disable = None if progress is None else not progress
    return tqdm(total=total, desc=desc, disable=disable, file=sys.stderr)


def _run_serial(fn, items, progress, desc):
    results = []
    with _progress_bar(progress, len(items), desc) as bar:
        for item in items:
            results.append(fn(item))
            bar.update(1)
    return results


#: The start of the warning loky gives when it replaces a worker (see _run_joblib).
_LOKY_WORKER_RESTART = "A worker stopped while some jobs were given to the executor"


def _run_joblib(fn, items, workers, progress, desc):
    import warnings

    from joblib import Parallel, delayed

    # "generator" (not "generator_unordered") yields in input order, which is the order
    # the results are returned in; the bar may lag behind finished tasks, never run ahead.
    parallel = Parallel(n_jobs=workers, backend="loky", return_as="generator")
    results = []
    # loky's leak guard stops a worker whose memory grew by 300 MB since its first task and
    # starts a new one, warning "A worker stopped while some jobs were given to the
    # executor. This can be caused by a too short worker timeout or by a memory leak." It
    # checks between tasks, after the result was sent: nothing is lost or run twice. Our
    # tasks grow that much without leaking (a study chain imports torch, Open3D or gtsam
    # on first use; strip templates are cached up to 160 MB), and a user can do nothing
    # about the message. The guard's threshold is a private constant of loky's worker
    # module, so the message can only be filtered: exactly this one, from loky, while this
    # pool runs (the filters are restored afterwards).
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore",
            message=_LOKY_WORKER_RESTART,
            category=UserWarning,
            module=r"joblib\.externals\.loky\.",
        )
        with _progress_bar(progress, len(items), desc) as bar:
            outputs = parallel(delayed(fn)(item) for item in items)
            try:
                for result in outputs:
                    results.append(result)
                    bar.update(1)
            finally:
                # An early exit (error, Ctrl-C) must not leave tasks running in the pool.
                outputs.close()
    return results


def _local_cluster(workers: int):
    """A local Dask cluster of ``workers`` single-threaded processes, no dashboard."""
    from distributed import LocalCluster

    return LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
    )


def _run_dask(fn, items, workers, scheduler, kind, progress, desc):
    from distributed import Client, as_completed

    cluster = _local_cluster(workers) if kind == LOCAL_CLUSTER else None
    try:
        try:
            client = Client(cluster if cluster is not None else scheduler)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"scheduler {scheduler!r}: cannot connect ({exc})") from exc
        try:
            # pure=False: equal items are separate tasks, never merged by key.
            futures = client.map(fn, items, pure=False)
            with _progress_bar(progress, len(futures), desc) as bar:
                for future in as_completed(futures):
                    if future.status == "error":
                        try:
                            future.result()  # re-raises the task's exception, original type
                        finally:
                            # On a shared cluster the other tasks would otherwise run on.
                            client.cancel(futures)
                    bar.update(1)
            return client.gather(futures)
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


@contextlib.contextmanager
def shared_scheduler(scheduler: str | None, workers: int) -> Iterator[str | None]:
    """The ``scheduler`` to pass to many :func:`map_tasks` calls in a row.

    ``"local-cluster"`` starts one :class:`distributed.LocalCluster` of ``workers``
    single-threaded processes (the cluster :func:`map_tasks` would start per call) for the
    whole block and yields its address; it is closed when the block ends. Any other value
    (None, an address) is yielded as it is.

    Parameters
    ----------
    scheduler : str or None
        As for :func:`map_tasks`.
    workers : int
        Dask workers of the local cluster.

    Yields
    ------
    str or None
        The scheduler for the calls inside the block.
    """
    if scheduler != LOCAL_CLUSTER:
        yield scheduler
        return
    cluster = _local_cluster(workers)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()
