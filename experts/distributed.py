"""Episode recording on a Ray cluster: the ``backend="ray"`` of :func:`experts.datasets.collect_episodes`.

    tensegrity-gym generate --dataset-id tensegrity/sixbar-ilqr-v0 --backend ray --workers 8 --address auto

Only the scheduling lives here. Each of the ``workers`` Ray actors (one CPU each) builds the
generation env and expert once with :func:`experts.datasets._init_worker` and records episodes with
:func:`experts.datasets._record_one`, exactly as a multiprocessing worker does; the actor returns the
episode's arrays and the driver writes them with :func:`experts.datasets.write_episode` (the same
atomic ``.npz`` rename), so a cluster needs no shared file system and the staging folder, the
lock and ``--resume`` work as on one machine. An episode is on disk as soon as it is finished:
a worker that dies loses only the episode it was recording, which goes back into the queue for a
fresh actor (up to :data:`MAX_WORKER_FAILURES` deaths per run; then the run stops with an error and
``--resume`` finishes it).

``address=None`` starts a private local Ray instance with ``workers`` CPUs for the run; ``"auto"``
joins the cluster of this machine (``ray start --head``), ``HOST:PORT`` (or ``ray://HOST:10001``)
a remote one. A Ray session that is already initialised (e.g. ``ray.init`` in a notebook) is used
as it is. Every node needs the same tensegrity-gym install (and, for DAgger, the actor policy
path).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

MAX_WORKER_FAILURES = 3  # worker deaths a run survives (each re-queues its unfinished episode)
INSTALL_HINT = "the ray backend needs Ray: pip install 'tensegrity-gym[cluster]'"


class WorkersLost(RuntimeError):
    """More than :data:`MAX_WORKER_FAILURES` Ray workers died; the finished episodes are on disk."""


def require_ray() -> Any:
    """The ``ray`` module, or ``ValueError`` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ValueError(INSTALL_HINT) from None
    return ray


@contextlib.contextmanager
def connected(address: str | None, workers: int) -> Iterator[Any]:
    """A Ray session for one run: the current one, a new local one, or a connection to ``address``."""
    ray = require_ray()
    if ray.is_initialized():
        yield ray
        return
    if address is None:
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, configure_logging=False)
    else:
        try:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        except (ConnectionError, RuntimeError) as exc:  # ray raises ConnectionError for a refused token too
            raise ValueError(f"cannot join the Ray cluster at {address!r}: {str(exc).strip().splitlines()[-1]}. "
                             "Is it started (`ray start --head`)? A cluster with token authentication (Ray's "
                             "default) also needs RAY_AUTH_MODE=token and its token (~/.ray/auth_token or "
                             "RAY_AUTH_TOKEN) here") from exc  # fmt: skip
    try:
        yield ray
    finally:
        ray.shutdown()


class EpisodeWorker:
    """One env and one expert (and DAgger actor) per Ray actor process, built once."""

    def __init__(self, config: Any, actor_path: str | None, beta: float) -> None:
        from experts import datasets

        datasets._init_worker(config, actor_path, beta)

    def ready(self) -> bool:
        return True

    def record(self, index: int) -> tuple[int, dict[str, Any], float]:
        import time

        from experts import datasets

        start = time.perf_counter()
        data = datasets._record_one(index)
        return index, data, time.perf_counter() - start


def collect_ray(
    config: Any,
    folder: Path,
    indices: Sequence[int],
    workers: int,
    actor_path: str | None = None,
    beta: float = 0.0,
    address: str | None = None,
) -> Iterator[float]:
    """Record episodes ``indices`` into ``folder`` on ``workers`` Ray actors; yields each episode's
    recording time (s) as soon as its file is written (in completion order)."""
    from experts.datasets import write_episode

    if not indices:
        return
    with connected(address, workers) as ray:
        from ray.exceptions import RayActorError

        remote_cls = ray.remote(num_cpus=1, max_restarts=0)(EpisodeWorker)
        queue = list(reversed(indices))  # pop() hands out the lowest index first
        pending: dict[Any, tuple[Any, int]] = {}  # object ref -> (actor, episode index)
        failures = 0

        def submit(actor: Any) -> None:
            if queue:
                index = queue.pop()
                pending[actor.record.remote(index)] = (actor, index)

        for _ in range(min(workers, len(indices))):
            submit(remote_cls.remote(config, actor_path, beta))
        try:
            while pending:
                (ref,), _ = ray.wait(list(pending), num_returns=1)
                actor, index = pending.pop(ref)
                try:
                    _, data, seconds = ray.get(ref)
                except RayActorError as exc:
                    failures += 1
                    if failures > MAX_WORKER_FAILURES:
                        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                        raise WorkersLost(f"{failures} Ray workers died (the last while recording episode {index}: "
                                           f"{first}); the finished episodes are kept in {folder}: rerun with --resume "
                                           "to finish") from exc  # fmt: skip
                    queue.append(index)
                    submit(remote_cls.remote(config, actor_path, beta))
                    continue
                write_episode(folder, index, data)
                submit(actor)
                yield seconds
        finally:  # an error or a stop: the episodes in flight stay missing (for --resume)
            for actor in {a for a, _ in pending.values()}:
                ray.kill(actor)
