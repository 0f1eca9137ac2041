"""A bounded queue of generation jobs run one at a time by a worker thread.

One model, one worker: on a CPU two motions sampled at once are no faster than one after the
other, and a second worker would double the memory. Requests beyond ``capacity`` waiting jobs
are refused at once (the server answers 503 with ``Retry-After``) instead of piling up.
"""

from __future__ import annotations

import itertools
import math
import queue
import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ikmo.errors import IkmoError

# A job's function: does the work, reporting (steps done, steps in all) as it goes.
Work = Callable[[Callable[[int, int], None]], Any]


class JobCancelledError(Exception):
    """Raised inside a job's work by its progress report once the job is cancelled: the
    sampler stops at its next step and the worker moves on."""


class QueueFullError(IkmoError):
    """Every waiting place is taken; ``retry_after`` is an estimate in whole seconds."""

    def __init__(self, message: str, retry_after: int) -> None:
        super().__init__(message)
        self.retry_after = retry_after


@dataclass
class Job:
    """One request's state; ``version`` grows on every change, so a watcher knows when to look."""

    id: str
    work: Work
    state: str = "queued"  # queued → running → done | failed | cancelled (a queued job may be cancelled at once)
    step: int = 0
    steps: int = 0
    result: Any = None
    error: str | None = None
    error_kind: str | None = None  # "input" (the request was wrong) or "internal"
    created: float = field(default_factory=time.time)
    started: float | None = None
    finished: float | None = None
    version: int = 0
    cancel_requested: bool = False

    @property
    def done(self) -> bool:
        return self.state in ("done", "failed", "cancelled")

    def status(self, position: int | None = None) -> dict[str, Any]:
        """What ``GET /jobs/{id}`` and the progress stream report."""
        out: dict[str, Any] = {
            "id": self.id,
            "state": self.state,
            "step": self.step,
            "steps": self.steps,
            "progress": self.step / self.steps if self.steps else (1.0 if self.state == "done" else 0.0),
        }
        if position is not None:
            out["position"] = position
        if self.started is not None:
            out["seconds"] = round((self.finished or time.time()) - self.started, 3)
        if self.error is not None:
            out["error"] = self.error
        return out


class JobQueue:
    """Accepts jobs while fewer than ``capacity`` wait, runs them in order on one thread and
    keeps the last ``keep`` finished ones for their results."""

    def __init__(self, capacity: int = 4, keep: int = 32) -> None:
        if capacity < 1:
            raise ValueError(f"capacity: expected at least 1 waiting place, got {capacity}")
        self.capacity = capacity
        self.keep = keep
        self._jobs: OrderedDict[str, Job] = OrderedDict()
        self._waiting: queue.Queue[Job | None] = queue.Queue()
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._durations: list[float] = []
        self._counter = itertools.count()
        self._worker = threading.Thread(target=self._run, name="ikmo-serve-worker", daemon=True)
        self._worker.start()

    def submit(self, work: Work) -> Job:
        """Queue ``work``; raises :class:`QueueFullError` when every place is taken."""
        with self._lock:
            waiting = sum(1 for j in self._jobs.values() if j.state == "queued")
            if waiting >= self.capacity:
                raise QueueFullError(
                    f"the server is busy: {waiting} requests are waiting (at most {self.capacity})",
                    retry_after=self._retry_after(waiting),
                )
            job = Job(id=f"{next(self._counter)}-{secrets.token_hex(6)}", work=work)
            self._jobs[job.id] = job
            self._evict()
        self._waiting.put(job)
        return job

    def get(self, job_id: str) -> Job | None:
        with self._lock:
            return self._jobs.get(job_id)

    def position(self, job: Job) -> int:
        """How many jobs run before ``job`` (0: it runs next or is running)."""
        with self._lock:
            ahead = 0
            for other in self._jobs.values():
                if other is job:
                    break
                if not other.done:
                    ahead += 1
            return ahead if job.state == "queued" else 0

    def cancel(self, job: Job) -> None:
        """Cancel ``job``: a waiting one at once (its place is free again), a running one at
        its next progress report (the sampler's next step); a finished one stays as it is."""
        with self._changed:
            if job.state == "queued":
                job.state, job.finished = "cancelled", time.time()
            elif job.state == "running":
                job.cancel_requested = True
            else:
                return
            job.version += 1
            self._changed.notify_all()

    def wait(self, job: Job, version: int, timeout: float) -> int:
        """Block until ``job`` changes past ``version`` or ``timeout`` passes; its version."""
        with self._changed:
            self._changed.wait_for(lambda: job.version != version, timeout=timeout)
            return job.version

    def stats(self) -> dict[str, Any]:
        with self._lock:
            states = [j.state for j in self._jobs.values()]
            return {
                "waiting": states.count("queued"),
                "running": states.count("running"),
                "capacity": self.capacity,
                "seconds_per_job": round(self._mean_duration(), 3) if self._durations else None,
            }

    def close(self) -> None:
        """Stop the worker after the job it is running."""
        self._waiting.put(None)
        self._worker.join(timeout=60)

    def _update(self, job: Job, **changes: Any) -> None:
        with self._changed:
            for k, v in changes.items():
                setattr(job, k, v)
            # Only finished motions feed the busy estimate (a cancelled or failed job's time says
            # nothing of a generation's), recorded with the state so a watcher sees both at once.
            if changes.get("state") == "done" and job.started is not None:
                self._durations = [*self._durations[-19:], job.finished - job.started]
            job.version += 1
            self._changed.notify_all()

    def _run(self) -> None:
        while (job := self._waiting.get()) is not None:
            with self._lock:
                if job.state != "queued":  # cancelled while it waited
                    continue
            self._update(job, state="running", started=time.time())

            def report(step: int, steps: int, job: Job = job) -> None:
                if job.cancel_requested:
                    raise JobCancelledError(job.id)
                self._update(job, step=step, steps=steps)

            try:
                result = job.work(report)
            except JobCancelledError:
                self._update(job, state="cancelled", finished=time.time())
            except (IkmoError, ValueError, FileNotFoundError) as e:  # the request's fault
                self._update(job, state="failed", error=str(e), error_kind="input", finished=time.time())
            except Exception as e:  # never let one request stop the worker
                self._update(job, state="failed", error=f"{type(e).__name__}: {e}", error_kind="internal", finished=time.time())
            else:
                self._update(job, state="done", result=result, finished=time.time())

    def _mean_duration(self) -> float:
        return sum(self._durations) / len(self._durations) if self._durations else 10.0

    def _retry_after(self, waiting: int) -> int:
        return max(1, math.ceil(self._mean_duration() * (waiting + 1)))

    def _evict(self) -> None:
        finished = [k for k, j in self._jobs.items() if j.done]
        for k in finished[: max(0, len(finished) - self.keep)]:
            del self._jobs[k]
