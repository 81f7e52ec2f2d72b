"""experts.distributed.run_jobs on local processes: results in job order and equal to the serial run, a
killed worker's unfinished job is run again (finished ones are not), errors name the bad argument."""

from __future__ import annotations

import contextlib
import os
import random
import signal
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from experts import distributed
from experts.distributed import WorkersLost, check_address, check_backend, run_jobs


def square_or_die(job: tuple[int, str | None, str]) -> tuple[int, int]:
    """``x * x`` (and the pid that ran it); logs each run in ``log``; SIGKILLs its own worker the first
    time it runs a job whose ``marker`` file does not exist yet."""
    x, marker, log = job
    Path(log, f"ran_{x}_{uuid.uuid4().hex}").touch()
    if marker is not None and not os.path.exists(marker):
        Path(marker).touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return x * x, os.getpid()


def runs_of(log: Path) -> list[int]:
    return sorted(int(p.name.split("_")[1]) for p in log.glob("ran_*"))


def test_process_pool_gives_the_serial_results_in_job_order(tmp_path):
    jobs = [(x, None, str(tmp_path)) for x in range(6)]
    seen = []
    serial = run_jobs(square_or_die, jobs)
    pooled = run_jobs(square_or_die, jobs, workers=2, on_result=lambda i, r: seen.append(i))
    assert [r[0] for r in serial] == [r[0] for r in pooled] == [x * x for x in range(6)]
    assert {r[1] for r in serial} == {os.getpid()}  # workers=1: here, one after the other
    assert os.getpid() not in {r[1] for r in pooled} and len({r[1] for r in pooled}) <= 2
    assert sorted(seen) == list(range(6))  # each result handed to on_result once, as it finished


def test_a_killed_worker_loses_only_its_unfinished_jobs(tmp_path):
    jobs = [(x, str(tmp_path / "killed") if x == 4 else None, str(tmp_path)) for x in range(8)]
    seen = []
    results = run_jobs(square_or_die, jobs, workers=2, on_result=lambda i, r: seen.append(i))
    assert (tmp_path / "killed").exists() and [r[0] for r in results] == [x * x for x in range(8)]
    assert sorted(seen) == list(range(8))  # no job reported twice
    ran = runs_of(tmp_path)
    assert set(ran) == set(range(8)) and ran.count(4) == 2
    assert len(ran) == len(jobs) + 1  # only the killed worker's job ran again


def test_more_deaths_than_allowed_raise_workers_lost_after_the_finished_jobs(tmp_path, monkeypatch):
    monkeypatch.setattr(distributed, "MAX_WORKER_FAILURES", 0)
    jobs = [(x, str(tmp_path / "killed") if x == 5 else None, str(tmp_path)) for x in range(6)]
    seen = []
    with pytest.raises(WorkersLost, match=r"1 workers died \(the last while running job 5"):
        run_jobs(square_or_die, jobs, workers=2, on_result=lambda i, r: seen.append(i))
    assert 5 not in seen and len(seen) >= 1  # the jobs before the death were handed back


def fail_on_three(x: int) -> int:
    if x == 3:
        raise ArithmeticError("three is not allowed")
    return x


def test_an_exception_in_a_job_is_raised_not_retried():
    for workers in (1, 2):
        with pytest.raises(ArithmeticError, match="three is not allowed") as info:
            run_jobs(fail_on_three, range(5), workers=workers)
    assert "fail_on_three" in str(info.value.__cause__)  # the worker's traceback


def refuse_to_start() -> None:
    raise LookupError("no such policy")


def test_an_exception_in_the_initializer_is_raised_not_retried():
    with pytest.raises(LookupError, match="no such policy"):
        run_jobs(fail_on_three, range(5), workers=2, initializer=refuse_to_start)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"workers": 0}, r"workers \(--workers\) must be an integer >= 1, got 0"),
        ({"workers": 2.0}, r"workers \(--workers\) must be an integer >= 1, got 2.0"),
        ({"backend": "dask"}, r"backend \(--backend\) must be one of process, ray, got 'dask'"),
        ({"address": "auto"}, r"address \(--address\) is for backend 'ray'"),
    ],
)
def test_bad_arguments_name_themselves(kwargs, message):
    args = {"workers": 1, "backend": "process", "address": None, **kwargs}
    with pytest.raises(ValueError, match=message):
        check_backend(**args)
    with pytest.raises(ValueError, match=message):
        run_jobs(abs, [1], **args)


@pytest.mark.parametrize("address", ["auto", "10.0.0.2:6379", "head-node:6379", "ray://head:10001", "[::1]:6379"])
def test_cluster_addresses(address):
    assert check_address(address) == address


@pytest.mark.parametrize("address", ["", "head", "head:0", "head:70000", "http://head:6379", "a b:1"])
def test_bad_cluster_addresses(address):
    with pytest.raises(ValueError, match=r"address \(--address\) must be 'auto', HOST:PORT or ray://HOST:PORT"):
        check_address(address)


def test_without_ray_the_ray_backend_names_the_extra(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(ValueError, match=r"tensegrity-gym\[cluster\]"):
        run_jobs(abs, [1], workers=2, backend="ray")


def big_result(x: int) -> np.ndarray:
    time.sleep(0.002)
    return np.full(200_000, x)  # 1.6 MB: a kill often lands while it is being sent


def _children() -> list[int]:
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            if ppid == os.getpid() and b"spawn_main" in (stat.parent / "cmdline").read_bytes():
                pids.append(int(stat.parent.name))
        except (OSError, IndexError, ValueError):
            continue
    return pids


def test_workers_killed_at_random_moments_never_hang_the_run(monkeypatch):
    """Kills land anywhere (starting, running, sending a result): each dead worker's job is rerun and the
    run ends with every result."""
    monkeypatch.setattr(distributed, "MAX_WORKER_FAILURES", 1000)
    rng, kills, stop = random.Random(0), [], threading.Event()

    def killer() -> None:
        while not stop.is_set() and len(kills) < 6:
            time.sleep(rng.uniform(0.05, 0.3))
            if pids := _children():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(rng.choice(pids), signal.SIGKILL)
                    kills.append(1)

    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    try:
        results = run_jobs(big_result, range(150), workers=2)
    finally:
        stop.set()
    assert [int(r[0]) for r in results] == list(range(150)) and all(r.shape == (200_000,) for r in results)
    assert kills, "no worker was killed"


def test_kept_builds_once_per_key_and_closes_the_previous_object():
    built, closed = [], []

    def build(name):
        built.append(name)
        return [name]

    a = distributed.kept("a", lambda: build("a"), closed.append)
    assert distributed.kept("a", lambda: build("again"), closed.append) is a and built == ["a"] and closed == []
    b = distributed.kept(("b", 1), lambda: build("b"), closed.append)
    assert b == ["b"] and closed == [["a"]]
    distributed.release_kept()
    distributed.release_kept()  # nothing kept: nothing to close
    assert closed == [["a"], ["b"]]


def _closed_port() -> int:
    import socket

    with socket.socket() as s:  # bound, then closed: nothing listens there
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("scheme", ["", "ray://"])
def test_a_dead_cluster_address_fails_fast_with_a_clear_error(scheme, monkeypatch):
    import time

    from experts.distributed import reachable

    address = f"{scheme}127.0.0.1:{_closed_port()}"
    start = time.perf_counter()
    with pytest.raises(ValueError, match=r"cannot reach the Ray cluster at .*Is it started"):
        reachable(address)
    assert time.perf_counter() - start < 30
    monkeypatch.setenv("RAY_ADDRESS", address.removeprefix("ray://"))  # "auto" follows RAY_ADDRESS
    with pytest.raises(ValueError, match="cannot reach the Ray cluster"):
        reachable("auto")


def test_a_listening_address_is_reachable(monkeypatch, tmp_path):
    import socket

    from experts.distributed import reachable

    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        reachable(f"127.0.0.1:{server.getsockname()[1]}")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path))  # no cluster file: ray.init itself says no cluster runs
    reachable("auto")


def test_run_jobs_on_a_dead_address_is_a_value_error():
    pytest.importorskip("ray")
    with pytest.raises(ValueError, match="cannot reach the Ray cluster"):
        run_jobs(abs, [1, 2], workers=2, backend="ray", address=f"127.0.0.1:{_closed_port()}")
