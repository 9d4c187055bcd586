"""Tests of locmap.parallel: serial, joblib and Dask backends give the same ordered results.

The task functions and the exception class live at module level so that worker processes
can import them (pytest puts this directory on ``sys.path``, and spawned workers inherit
it).
"""

from __future__ import annotations

import socket
import time

import dask
import distributed  # loads distributed's config defaults before any dask.config.set
import numpy as np
import pytest

from locmap.errors import ConfigError, DatasetFormatError, InputError, LocmapError
from locmap.parallel import LOCAL_CLUSTER, map_tasks, spawn_seeds


class TaskFailed(LocmapError):
    """Raised by a task on purpose."""


def _draw(item: tuple[int, int]) -> np.ndarray:
    index, seed = item
    rng = np.random.default_rng(seed)
    return rng.normal(size=4) + index


def _sleepy(item: tuple[int, int]) -> int:
    # Later items finish first: the results must still come back in input order.
    index, n = item
    time.sleep(0.03 * (n - index))
    return index * index


def _fail_at_three(item: int) -> int:
    if item == 3:
        raise TaskFailed(f"task {item} failed")
    return item


def _bad_file(item: int) -> int:
    raise DatasetFormatError("bad row", path="log.tum", line=item, field="t")


def _square(item: int) -> int:
    return item * item


def _items(n: int = 12, seed: int = 42) -> list[tuple[int, int]]:
    return list(enumerate(spawn_seeds(seed, n)))


@pytest.fixture(scope="module")
def cluster_address():
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    )
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


# ----------------------------------------------------------------------------------------
# spawn_seeds
# ----------------------------------------------------------------------------------------


def test_spawn_seeds_deterministic_and_distinct():
    a = spawn_seeds(7, 100)
    assert a == spawn_seeds(7, 100)
    assert len(set(a)) == 100
    assert all(isinstance(s, int) and 0 <= s < 2**32 for s in a)
    assert spawn_seeds(7, 10) == a[:10]  # task i's seed does not depend on the count
    assert spawn_seeds(8, 10) != a[:10]
    assert spawn_seeds(7, 0) == []
    assert spawn_seeds(np.int64(7), 3) == a[:3]


def test_spawn_seeds_none_draws_entropy():
    assert len(spawn_seeds(None, 3)) == 3
    assert spawn_seeds(None, 4) != spawn_seeds(None, 4)


@pytest.mark.parametrize(("seed", "n"), [(-1, 3), (1.5, 3), (True, 3), (1, -1), (1, 2.0)])
def test_spawn_seeds_rejects_bad_input(seed, n):
    with pytest.raises(InputError):
        spawn_seeds(seed, n)


# ----------------------------------------------------------------------------------------
# Serial and joblib
# ----------------------------------------------------------------------------------------


def test_serial_and_joblib_agree():
    items = _items()
    serial = map_tasks(_draw, items)
    parallel = map_tasks(_draw, items, workers=2)
    assert len(serial) == len(parallel) == len(items)
    assert all(np.array_equal(a, b) for a, b in zip(serial, parallel, strict=True))
    # Different tasks really do get different streams.
    assert not np.array_equal(serial[0] - 0, serial[1] - 1)


def test_serial_runs_in_process_with_any_callable():
    seen = []
    assert map_tasks(lambda x: seen.append(x) or x + 1, iter([1, 2, 3])) == [2, 3, 4]
    assert seen == [1, 2, 3]


def test_empty_items():
    assert map_tasks(_square, []) == []
    assert map_tasks(_square, [], workers=2) == []
    assert map_tasks(_square, [], scheduler=LOCAL_CLUSTER) == []  # starts no cluster


def test_joblib_preserves_order_when_tasks_finish_out_of_order():
    n = 6
    assert map_tasks(_sleepy, [(i, n) for i in range(n)], workers=2) == [i * i for i in range(n)]


def test_joblib_runs_lambdas():
    assert map_tasks(lambda x: -x, range(5), workers=2) == [0, -1, -2, -3, -4]


@pytest.mark.parametrize("workers", [1, 2])
def test_exception_type_propagates(workers):
    with pytest.raises(TaskFailed, match="task 3 failed"):
        map_tasks(_fail_at_three, range(6), workers=workers)


@pytest.mark.parametrize("workers", [1, 2])
def test_locmap_error_with_keyword_fields_propagates(workers):
    with pytest.raises(DatasetFormatError) as info:
        map_tasks(_bad_file, [5], workers=workers)
    assert (info.value.path, info.value.line, info.value.field) == ("log.tum", 5, "t")


# ----------------------------------------------------------------------------------------
# Argument checks
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("workers", [0, -2, 1.5, True, "2", None])
def test_invalid_workers(workers):
    with pytest.raises(InputError, match="workers"):
        map_tasks(_square, [1], workers=workers)


@pytest.mark.parametrize(
    "scheduler", ["", "threads", "localcluster", "tcp://", "http://host:8786", "host:port", 5]
)
def test_invalid_scheduler(scheduler):
    with pytest.raises(ConfigError, match="scheduler"):
        map_tasks(_square, [1], scheduler=scheduler)


def test_unreachable_scheduler_is_a_config_error():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    # Nothing listens on the port now; keep the connection retries short.
    with (
        dask.config.set({"distributed.comm.timeouts.connect": "1s"}),
        pytest.raises(ConfigError, match="cannot connect"),
    ):
        map_tasks(_square, [1], scheduler=f"tcp://127.0.0.1:{port}")


# ----------------------------------------------------------------------------------------
# Progress
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("workers", [1, 2])
def test_progress_bar_shown_when_asked(capsys, workers):
    assert map_tasks(_square, range(3), workers=workers, progress=True, desc="squares") == [0, 1, 4]
    err = capsys.readouterr().err
    assert "squares" in err and "3/3" in err


def test_progress_bar_off_when_stderr_is_not_a_terminal(capsys):
    map_tasks(_square, range(3), desc="squares")  # captured stderr is not a tty
    map_tasks(_square, range(3), progress=False, desc="squares")
    assert capsys.readouterr().err == ""


# ----------------------------------------------------------------------------------------
# Dask
# ----------------------------------------------------------------------------------------


@pytest.mark.timeout(120)
def test_local_cluster_agrees_with_serial_and_joblib():
    items = _items()
    serial = map_tasks(_draw, items)
    joblib_out = map_tasks(_draw, items, workers=2)
    dask_out = map_tasks(_draw, items, workers=2, scheduler=LOCAL_CLUSTER)
    assert all(np.array_equal(a, b) for a, b in zip(serial, joblib_out, strict=True))
    assert all(np.array_equal(a, b) for a, b in zip(serial, dask_out, strict=True))


@pytest.mark.timeout(120)
def test_address_preserves_order_and_leaves_cluster_running(cluster_address, capsys):
    n = 6
    items = [(i, n) for i in range(n)]
    out = map_tasks(_sleepy, items, scheduler=cluster_address, progress=True, desc="dask")
    assert out == [i * i for i in range(n)]
    assert "6/6" in capsys.readouterr().err
    # The client was closed, the cluster was not: a second call works.
    assert map_tasks(_square, range(4), scheduler=cluster_address) == [0, 1, 4, 9]


@pytest.mark.timeout(120)
def test_address_without_scheme(cluster_address):
    host_port = cluster_address.removeprefix("tcp://")
    assert map_tasks(_square, [3, 4], scheduler=host_port) == [9, 16]


@pytest.mark.timeout(120)
def test_dask_equal_items_are_separate_tasks(cluster_address):
    assert map_tasks(_square, [2, 2, 2], scheduler=cluster_address) == [4, 4, 4]


@pytest.mark.timeout(120)
def test_dask_exception_types_propagate(cluster_address):
    with pytest.raises(TaskFailed, match="task 3 failed"):
        map_tasks(_fail_at_three, range(6), scheduler=cluster_address)
    with pytest.raises(DatasetFormatError) as info:
        map_tasks(_bad_file, [5], scheduler=cluster_address)
    assert info.value.line == 5
