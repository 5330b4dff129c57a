"""The study engine shared by ``vsc-ros sweep`` and ``vsc-ros montecarlo``: batched simulations on Dask.

A study is a list of rows, each the full validated parameters of one ROS-free simulation. Rows that
differ only in their plant (:func:`vsc_ros.scenarios.factories.batch_key`) are cut into batches; a batch is one
task, one :func:`vsc_ros.scenarios.factories.build_batch` simulation advancing its B plants and controllers at
once. Tasks run on ``dask.distributed``: by default a LocalCluster of single-threaded worker processes,
one per core of this machine (nothing to start); with ``scheduler`` an existing cluster
(``dask scheduler`` / ``dask worker`` processes anywhere that can import vsc_ros).

A batch row is bit for bit the single run of its parameters (the batch axis only broadcasts), so the
results do not depend on how the rows are cut, how many workers there are, or which one runs a task.
When a worker dies, Dask runs its tasks again on the others (up to
``distributed.scheduler.allowed-failures`` times, then :class:`EngineError`).
"""
from __future__ import annotations

import logging
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass

import numpy as np

from vsc_ros import scenarios
from vsc_ros.analysis.metrics import result_metrics

#: rows per task: the closed-form two-link arm is one numpy expression over the batch (per-step numpy
#: overhead amortises up to about a thousand rows); Pinocchio arms are computed row by row, where
#: larger batches gain little
MAX_BATCH = {"two_link": 1024}
MAX_BATCH_PINOCCHIO = 128
#: recorded arrays per batch (q, q_dot, effort, commanded, sigma) are kept under this many bytes
MAX_BATCH_BYTES = 256e6
#: the controller signals a study needs (metrics): the rest are not recorded
STUDY_SIGNALS = ("sliding_surface",)


#: worker processes per core at most: a study's tasks are CPU-bound, more workers only add processes
MAX_WORKERS_PER_CORE = 4
#: memory of one LocalCluster worker process with the models imported (measured: about 160 MB RSS)
WORKER_BYTES = 170e6


def check_workers(workers: int | None, tasks: int) -> None:
    """EngineError, with the figures, unless ``workers`` is between 1 and the study's ``tasks`` (samples),
    at most :data:`MAX_WORKERS_PER_CORE` per core of this machine, and their processes fit in memory."""
    if workers is None:
        return
    cores = os.cpu_count() or 1
    if workers < 1:
        raise EngineError(f"--workers must be >= 1, got {workers}")
    if workers > max(1, tasks):
        raise EngineError(f"--workers {workers} is more than the study's {tasks} simulation(s): "
                          f"at most {max(1, tasks)} would ever have work")
    if workers > MAX_WORKERS_PER_CORE * cores:
        raise EngineError(f"--workers {workers} is more than {MAX_WORKERS_PER_CORE} per core of this machine "
                          f"({cores} cores: at most {MAX_WORKERS_PER_CORE * cores})")
    try:
        scenarios.check_fits(workers * WORKER_BYTES, f"{workers} worker processes", "use fewer --workers")
    except scenarios.ScenarioError as error:
        raise EngineError(str(error)) from None


def probe_scheduler(address: str, timeout: float) -> None:
    """EngineError unless a Dask scheduler answers at ``address`` within ``timeout`` s: a closed port, a
    host that does not answer and a listener that is not a Dask scheduler (never says anything) alike."""
    import asyncio

    from distributed.comm import connect
    from distributed.core import send_recv

    async def identity():
        comm = await asyncio.wait_for(connect(address, timeout=timeout), timeout)
        try:
            return await asyncio.wait_for(send_recv(comm, op="identity"), timeout)
        finally:
            comm.abort()

    try:
        answer = asyncio.run(identity())
    except (OSError, TimeoutError, ValueError) as error:
        reason = str(error) or f"no Dask answer within {timeout:g} s"
        raise EngineError(f"cannot reach the Dask scheduler at {address}: {reason}") from None
    except Exception as error:  # noqa: BLE001 - whatever a foreign server answers: not a scheduler
        raise EngineError(f"{address} is not a Dask scheduler ({type(error).__name__}: {error})") from None
    if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
        raise EngineError(f"{address} is not a Dask scheduler (it answered {str(answer)[:80]!r})")


def _import_core() -> None:
    import vsc_ros.analysis.metrics  # noqa: F401 - imported for its cost alone, before the clock runs
    import vsc_ros.core.models.pinocchio_arm  # noqa: F401 - the same
    import vsc_ros.scenarios.factories  # noqa: F401 - the same


class EngineError(RuntimeError):
    """The cluster cannot be reached or a task failed; the message says which and why."""


def evaluate_batch(rows: list[dict], duration: float, trajectory_points: int = 0) -> list[dict]:
    """Simulate ``rows`` as one batch; per row the joint metrics (simulate's, plus the largest deviation
    from the ideal response (14) where the scenario defines one), ``diverged_at_s`` and optionally the
    joint angles at about ``trajectory_points`` instants (``trajectory``: (points, n) rad, ``trajectory_t``)."""
    scenario = scenarios.build_batch(rows)
    result = scenarios.run_simulation(scenario, duration, signals=STUDY_SIGNALS)
    n = len(result.joint_names)
    ideal = scenarios.ideal_response(rows[0], result.t, n)
    stride = max(1, len(result.t) // trajectory_points) if trajectory_points else 0
    out = []
    for b in range(len(rows)):
        diverged = float(result.diverged_at[b])
        if math.isnan(diverged):
            joints = result_metrics(result.sample(b))
            if ideal is not None:
                for joint, value in zip(joints, np.abs(result.q[:, b] - ideal).max(axis=0)):
                    joint["max_ideal_deviation_rad"] = float(value)
        else:  # no metric of a run that blew up is meaningful
            names = ("reaching_time_s", "settling_time_s", "final_abs_error_rad", "rms_error_rad", "peak_abs_effort",
                     "effort_total_variation") + (("max_ideal_deviation_rad",) if ideal is not None else ())
            joints = [dict({"name": j}, **dict.fromkeys(names)) for j in result.joint_names]
        row = {"diverged_at_s": None if math.isnan(diverged) else diverged, "joints": joints}
        if stride:
            row["trajectory"] = result.q[::stride, b].copy()
            row["trajectory_t"] = result.t[::stride]
        out.append(row)
    return out


@dataclass
class Batch:
    """One task: the indices (into the study's rows) it simulates."""

    indices: list[int]


def plan_batches(rows: list[dict], workers: int, duration: float) -> list[Batch]:
    """Group rows that can share a simulation, cut each group into about two tasks per worker."""
    groups: dict[str, list[int]] = {}
    for index, row in enumerate(rows):
        groups.setdefault(scenarios.batch_key(row), []).append(index)
    batches = []
    for indices in groups.values():
        row = rows[indices[0]]
        steps = int(round(duration / row["control_period"]))
        n = len(row.get("reference.final_deg") or row.get("plant.initial_position_deg") or [0, 0, 0])
        memory_cap = max(1, int(MAX_BATCH_BYTES / (5 * 8 * steps * n)))
        cap = min(MAX_BATCH.get(row["arm"], MAX_BATCH_PINOCCHIO), memory_cap)
        size = max(1, min(cap, math.ceil(len(indices) / (2 * max(1, workers)))))
        batches += [Batch(indices[i:i + size]) for i in range(0, len(indices), size)]
    return batches


class Engine:
    """A Dask client for studies: ``with Engine(workers=2) as engine: engine.run(rows, duration)``.

    ``workers``: size of the embedded LocalCluster (default: this machine's cores); ``scheduler``:
    address of an existing one (``tcp://HOST:PORT``), then ``workers`` is ignored.
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None, connect_timeout: float = 10.0):
        if workers is not None and workers < 1:
            raise EngineError(f"--workers must be >= 1, got {workers}")
        self.requested_workers = workers or os.cpu_count() or 1
        self.scheduler = scheduler
        self.connect_timeout = connect_timeout
        self.client = None
        self.cluster = None
        self.scratch = None

    def __enter__(self) -> "Engine":
        from dask.distributed import Client, LocalCluster

        if self.scheduler:
            probe_scheduler(self.scheduler, self.connect_timeout)
            try:
                self.client = Client(self.scheduler, timeout=f"{self.connect_timeout}s")
            except (OSError, TimeoutError, ValueError) as error:
                raise EngineError(f"cannot reach the Dask scheduler at {self.scheduler}: {error}") from None
        else:
            # the workers' scratch space in a directory of this run's, removed at the end (Dask's default,
            # $TMPDIR/dask-scratch-space, stays behind)
            import dask

            self.scratch = tempfile.mkdtemp(prefix="vsc_ros-dask-")
            self._config = dask.config.set({"temporary-directory": self.scratch})   # the scheduler's and nannies'
            try:
                self.cluster = LocalCluster(n_workers=self.requested_workers, threads_per_worker=1, processes=True,
                                            dashboard_address=":0", worker_dashboard_address=":0",
                                            local_directory=self.scratch,
                                            silence_logs=logging.ERROR)  # ":0": any free port, no clash
                self.client = Client(self.cluster)
            except BaseException:
                self.__exit__()
                raise
        return self

    def __exit__(self, *exc) -> None:
        try:
            if self.client is not None:
                self.client.close()
            if self.cluster is not None:
                self.cluster.close()
        finally:
            if self.scratch is not None:
                self._config.__exit__(None, None, None)
                shutil.rmtree(self.scratch, ignore_errors=True)
                self.scratch = None

    @property
    def workers(self) -> int:
        """Workers the scheduler knows now."""
        return len(self.client.scheduler_info(n_workers=-1)["workers"])

    def wait_for_workers(self, count: int = 1, timeout: float = 30.0) -> None:
        try:
            self.client.wait_for_workers(count, timeout=timeout)
        except TimeoutError:
            raise EngineError(f"no {count} worker(s) joined the scheduler within {timeout:g} s") from None

    def run(self, rows: list[dict], duration: float, trajectory_points: int = 0, progress=None,
            trajectory_rows: int = 1000) -> list[dict]:
        """Every row's result (:func:`evaluate_batch`), in row order; trajectories for (about) the first
        ``trajectory_rows`` rows. ``progress(done, total, elapsed_s)`` after each task."""
        from dask.distributed import as_completed
        from distributed.scheduler import KilledWorker

        self.wait_for_workers(1)
        batches = plan_batches(rows, self.workers, duration)
        self.client.run(_import_core)  # every worker imports (Pinocchio, the models) before the clock runs
        futures = {self.client.submit(evaluate_batch, [rows[i] for i in batch.indices], duration,
                                      trajectory_points if batch.indices[0] < trajectory_rows else 0,
                                      pure=False): batch for batch in batches}
        results: list[dict | None] = [None] * len(rows)
        start = time.monotonic()
        done = 0
        try:
            for future in as_completed(futures):
                batch = futures[future]
                try:
                    values = future.result()
                except KilledWorker as error:
                    raise EngineError(f"workers died running samples {batch.indices[0]}-{batch.indices[-1]} "
                                      f"({error}); the study stopped, nothing was written") from None
                except scenarios.ScenarioError:
                    raise
                except Exception as error:  # noqa: BLE001 - a failed task, reported with what failed
                    raise EngineError(f"samples {batch.indices[0]}-{batch.indices[-1]} failed: "
                                      f"{type(error).__name__}: {error}") from None
                for index, value in zip(batch.indices, values):
                    results[index] = value
                done += len(batch.indices)
                if progress is not None:
                    progress(done, len(rows), time.monotonic() - start)
        finally:
            for future in futures:
                future.cancel()
        return results
