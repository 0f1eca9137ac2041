"""The HTTP application of ``ikmo serve``: the model loaded once, jobs through a bounded queue.

=======  ========================  =========================================================
method   path                      answer
=======  ========================  =========================================================
GET      /health                   model, skeleton, queue state
POST     /jobs                     202 + the job's id and URLs; 422 bad spec; 503 busy
GET      /jobs/{id}                state, progress (0–1), step, error
GET      /jobs/{id}/events         server-sent events: ``status`` on every change, then
                                   ``done`` or ``failed``
GET      /jobs/{id}/result         the motion: ``?format=npz`` (default; ``&sample=i``) or
                                   ``json`` (every sample)
DELETE   /jobs/{id}                cancel: a waiting job at once, a running one at its next
                                   sampler step; its place in the queue is free again
POST     /generate                 submit and wait: the result as ``/jobs/{id}/result``; a
                                   client that hangs up cancels its job
=======  ========================  =========================================================

The body of ``POST /jobs`` and ``/generate`` is a MotionSpec, or ``{"spec": MotionSpec,
"samples", "seed", "steps", ...}`` (:class:`~ikmo.serve.request.GenerateRequest`).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Any

from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import JSONResponse, Response, StreamingResponse

from ikmo.errors import IkmoError
from ikmo.motion_file import MotionFile
from ikmo.serve.guard import LOCAL_HOSTS, BodyTooLargeError, LocalGuard, read_body
from ikmo.serve.jobs import Job, JobQueue, QueueFullError
from ikmo.serve.request import GenerateRequest
from ikmo.spec import MotionSpec

# Turns a validated request into motion files, reporting (steps done, steps in all).
Runner = Callable[[GenerateRequest, MotionSpec, Callable[[int, int], None]], list[MotionFile]]


@dataclass(frozen=True)
class ServeSettings:
    """Limits and names of one server."""

    allowed_hosts: tuple[str, ...] = LOCAL_HOSTS
    max_body: int = 4 * 1024 * 1024  # bytes: a spec with 196 keyframes is ~0.3 MB
    queue: int = 4  # waiting requests beyond the running one
    wait_timeout: float = 600.0  # seconds POST /generate waits before answering 504
    keepalive: float = 10.0  # seconds between keep-alive comments on an idle event stream


def motion_json(motion: MotionFile) -> dict[str, Any]:
    """A motion as JSON (the arrays as nested lists), for clients without numpy."""
    return {
        "text": motion.text,
        "skeleton": motion.skeleton,
        "fps": motion.fps,
        "frames": motion.frames,
        "joints": motion.joints.round(6).tolist(),
        "traj": motion.traj.round(6).tolist(),
        "traj_mask": motion.traj_mask.tolist(),
        "pose_mask": motion.pose_mask.tolist(),
        "meta": motion.meta,
    }


def pipeline_runner(pipeline: Any) -> Runner:
    """The runner of a loaded :class:`~ikmo.pipeline.IKMoPipeline`."""

    def run(request: GenerateRequest, spec: MotionSpec, report: Callable[[int, int], None]) -> list[MotionFile]:
        spec = request.with_images(spec)
        return pipeline.generate_spec(spec, samples=request.samples, options=request.options(callback=report))

    return run


def create_app(runner: Runner, settings: ServeSettings | None = None, *, info: dict[str, Any] | None = None) -> Any:
    """The ASGI application (FastAPI behind :class:`LocalGuard`). ``info`` goes into
    ``/health`` (model name, skeleton, ...)."""
    settings = settings or ServeSettings()
    jobs = JobQueue(capacity=settings.queue)

    @contextlib.asynccontextmanager
    async def lifespan(_: Any) -> AsyncIterator[None]:
        yield
        jobs.close()

    app = FastAPI(title="ikmo", description="Motion from text, a pelvis path and keyframe poses.", lifespan=lifespan)
    app.state.jobs = jobs

    def find(job_id: str) -> Job:
        job = jobs.get(job_id)
        if job is None:
            raise HTTPException(404, f"no job {job_id!r} (finished jobs are kept for the last {jobs.keep} requests)")
        return job

    async def submit(http: Request) -> Job:
        try:
            body = json.loads(await read_body(http.stream(), settings.max_body))
        except BodyTooLargeError as e:
            raise HTTPException(413, str(e)) from None
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise HTTPException(422, f"request body: not JSON ({e})") from None
        try:
            request, spec = GenerateRequest.parse(body)
        except (IkmoError, ValueError) as e:
            raise HTTPException(422, str(e)) from None
        try:
            return jobs.submit(lambda report: runner(request, spec, report))
        except QueueFullError as e:
            raise HTTPException(503, str(e), headers={"Retry-After": str(e.retry_after)}) from None

    def urls(job: Job) -> dict[str, str]:
        base = f"/jobs/{job.id}"
        return {"status": base, "events": f"{base}/events", "result": f"{base}/result"}

    def result_response(job: Job, fmt: str, sample: int) -> Response:
        if job.state == "failed":
            code = 422 if job.error_kind == "input" else 500
            raise HTTPException(code, job.error or "generation failed")
        if job.state == "cancelled":
            raise HTTPException(410, f"job {job.id} was cancelled")
        if not job.done:
            raise HTTPException(409, f"job {job.id} is {job.state}; wait for it (GET {urls(job)['events']})")
        motions: list[MotionFile] = job.result
        if fmt == "json":
            return JSONResponse({"motions": [motion_json(m) for m in motions]})
        if fmt != "npz":
            raise HTTPException(422, f"format: expected 'npz' or 'json', got {fmt!r}")
        if not 0 <= sample < len(motions):
            raise HTTPException(422, f"sample: expected 0..{len(motions) - 1}, got {sample}")
        return Response(
            motions[sample].to_bytes(),
            media_type="application/x-npz",
            headers={"X-Ikmo-Samples": str(len(motions)), "Content-Disposition": f'attachment; filename="motion_{sample}.npz"'},
        )

    @app.get("/health")
    def health() -> dict[str, Any]:
        return {"status": "ok", **(info or {}), "queue": jobs.stats()}

    @app.post("/jobs", status_code=202)
    async def post_job(http: Request) -> dict[str, Any]:
        job = await submit(http)
        return {**job.status(jobs.position(job)), **urls(job)}

    @app.get("/jobs/{job_id}")
    def get_job(job_id: str) -> dict[str, Any]:
        job = find(job_id)
        return {**job.status(jobs.position(job)), **urls(job)}

    @app.get("/jobs/{job_id}/events")
    async def job_events(job_id: str) -> StreamingResponse:
        job = find(job_id)

        async def stream() -> AsyncIterator[str]:
            version = -1
            while True:
                if job.version != version:
                    version = job.version
                    event = job.state if job.done else "status"
                    yield f"event: {event}\ndata: {json.dumps(job.status(jobs.position(job)))}\n\n"
                    if job.done:
                        return
                if await asyncio.to_thread(jobs.wait, job, version, settings.keepalive) == version:
                    yield ": keep-alive\n\n"

        return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-cache"})

    @app.delete("/jobs/{job_id}")
    def cancel_job(job_id: str) -> dict[str, Any]:
        job = find(job_id)
        jobs.cancel(job)
        return {**job.status(jobs.position(job)), **urls(job)}

    @app.get("/jobs/{job_id}/result")
    def job_result(job_id: str, format: str = "npz", sample: int = 0) -> Response:
        return result_response(find(job_id), format, sample)

    @app.post("/generate")
    async def generate(http: Request, format: str = "npz", sample: int = 0) -> Response:
        job = await submit(http)
        version = -1
        deadline = asyncio.get_running_loop().time() + settings.wait_timeout
        while not job.done:
            left = deadline - asyncio.get_running_loop().time()
            if left <= 0:
                raise HTTPException(504, f"job {job.id} is still {job.state}; follow it at {urls(job)['events']}")
            if await http.is_disconnected():  # nobody is waiting for it: free the worker
                jobs.cancel(job)
            version = await asyncio.to_thread(jobs.wait, job, version, min(left, 0.5))
        return result_response(job, format, sample)

    return LocalGuard(app, allowed_hosts=settings.allowed_hosts, max_body=settings.max_body)
