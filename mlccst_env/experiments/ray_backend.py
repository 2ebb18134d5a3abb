"""Ray backend of :func:`~mlccst_env.experiments.run_scale`: one Ray task per trial.

``run_scale(backend="ray")`` (``mlccst scale --backend ray``) hands its pending
:class:`~mlccst_env.experiments.TrialSpec` list to :func:`run_ray`, which runs the same pure
:func:`~mlccst_env.experiments.run_trial` in Ray worker processes, on this machine or on a
cluster (``docs/cluster.md``). Rows stream back through ``finish`` as each trial ends
(``ray.wait``), so the caller's progress bar, incremental ``scale.csv`` and resume behave as
with the local process pool.

Runtime: with ``address=None`` a private local runtime is started (``address="local"``, so a
cluster already running on this machine is not joined by accident) with ``num_cpus=workers``
(default: all cores); with an address (``"HEAD:6379"``, ``"auto"``, ``"ray://..."``) the
cluster is joined. If Ray is already initialised in this process (a notebook that called
``ray.init(runtime_env=...)``), that runtime is used as is. The runtime is shut down at the end
only if this call started it.

Failures: a trial whose task raises (:class:`ray.exceptions.RayTaskError`) or whose worker dies
(:class:`ray.exceptions.WorkerCrashedError`, a lost node) is retried once by Ray
(``max_retries=1, retry_exceptions=True``) and then recorded as a ``status="failed"`` row with
a one-line error; finished rows are never lost. (An exception *inside* the rollout is already
caught by ``run_trial`` and comes back as an ordinary failed row, with no retry: the trial is
deterministic, so it would fail again.)

Ray is an optional dependency: ``pip install 'mlccst_env[ray]'`` (core ``ray``, no RLlib).
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Callable, Sequence
from contextlib import suppress
from itertools import islice
from typing import TYPE_CHECKING

from ..errors import ConfigError, require

if TYPE_CHECKING:  # pragma: no cover - the trial type only
    from .trials import TrialSpec

__all__ = ["run_ray"]

#: attempts per trial on Ray: the first run and one retry
ATTEMPTS = 2


def failed_row(spec: TrialSpec, exc: BaseException) -> dict:
    """The ``scale.csv`` row of a trial whose Ray task failed twice (one-line ``error``)."""
    cause = getattr(exc, "cause", None)  # RayTaskError carries the trial's own exception
    err = cause if isinstance(cause, BaseException) else exc
    msg = " ".join(str(err).split())
    return {"size": spec.size, "seed": spec.seed, "method": spec.method, "steps": spec.steps,
            "status": "failed",
            "error": f"{type(err).__name__} on Ray after {ATTEMPTS} attempts: {msg}"[:500]}


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast on a ``HOST:PORT`` nobody listens at (``ray.init`` would wait minutes)."""
    host, sep, port = address.rpartition(":")
    if "://" in address or not sep or not port.isdigit():
        return  # "auto", "ray://...": left to Ray
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ConfigError(f"no Ray head answers at address {address!r} ({exc}); start one "
                          f"there with `ray start --head` or check the address") from None


def _connect(ray, workers: int | None, address: str | None) -> bool:
    """Initialise Ray if needed; returns whether this call started (and must stop) it."""
    if address is not None:
        _check_reachable(address)
    if ray.is_initialized():
        return False
    quiet = {"log_to_driver": False, "logging_level": logging.ERROR}
    if address is None:
        ray.init(address="local", num_cpus=workers or os.cpu_count() or 1,
                 include_dashboard=False, **quiet)
        return True
    try:
        ray.init(address=address, **quiet)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        raise ConfigError(f"cannot join the Ray cluster at address {address!r}: "
                          f"{' '.join(str(exc).split())}") from exc
    return True


def run_ray(specs: Sequence[TrialSpec], trial: Callable[[TrialSpec], dict],
            finish: Callable[[dict], None], workers: int | None = None,
            address: str | None = None) -> int:
    """Run ``trial(spec)`` for every spec as a Ray task and call ``finish(row)`` as each ends.

    :param specs: the trials, submitted largest team first (the stragglers are short ones).
    :param trial: a picklable ``TrialSpec -> dict`` function (normally ``run_trial``; it must
        be importable on every node, i.e. ``mlccst_env`` installed there).
    :param finish: called on the driver with each row, in completion order.
    :param workers: with a local runtime its ``num_cpus`` (default all cores); on a cluster the
        most trials in flight at once (default: all, Ray queues them on free CPUs).
    :param address: a Ray cluster address; ``None`` starts a local runtime.
    :returns: the number of trials that did not run because the runtime itself went away
        (rerun to resume them); ``0`` normally.
    """
    ray = require("ray", "ray")
    from ray.exceptions import RayError

    started = _connect(ray, workers, address)
    try:
        task = ray.remote(num_cpus=1, max_retries=ATTEMPTS - 1, retry_exceptions=True)(trial)
        todo = iter(sorted(specs, key=lambda s: -s.size))
        limit = workers or len(specs)
        running: dict = {}
        finished = 0

        def submit() -> None:
            for spec in islice(todo, max(limit - len(running), 0)):
                name = f"trial N={spec.size} seed={spec.seed} {spec.method}"
                running[task.options(name=name).remote(spec)] = spec

        submit()
        try:
            while running:
                try:
                    done, _ = ray.wait(list(running), num_returns=1)
                except RayError:  # the runtime itself is gone; what is on disk stays
                    break
                for ref in done:
                    spec = running.pop(ref)
                    try:
                        row = ray.get(ref)
                    except RayError as exc:
                        row = failed_row(spec, exc)
                    finish(row)
                    finished += 1
                submit()
        finally:
            for ref in running:  # Ctrl-C or a lost runtime: do not leave tasks behind
                with suppress(RayError):
                    ray.cancel(ref, force=True)
        return len(specs) - finished
    finally:
        if started:
            ray.shutdown()
