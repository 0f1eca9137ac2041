"""A client of ``ikmo serve`` on the standard library alone: what ``ikmo generate --server``
uses, and the shape the Blender add-on's own copy follows (Blender's Python has no ikmo)."""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from typing import Any

from ikmo.errors import IkmoError
from ikmo.motion_file import MotionFile


class ServerError(IkmoError):
    """The server refused the request, failed it, or could not be reached."""

    def __init__(self, message: str, status: int | None = None, retry_after: int | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.retry_after = retry_after


class ServeClient:
    """Talks to one server at ``url`` (e.g. ``http://127.0.0.1:8765``)."""

    def __init__(self, url: str, timeout: float = 30.0) -> None:
        self.url = url.rstrip("/")
        self.timeout = timeout

    def _open(self, path: str, body: dict[str, Any] | None = None, timeout: float | None = None, method: str | None = None) -> Any:
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.url + path, data=data, method=method or ("GET" if data is None else "POST"))
        if data is not None:
            request.add_header("Content-Type", "application/json")
        try:
            return urllib.request.urlopen(request, timeout=timeout or self.timeout)
        except urllib.error.HTTPError as e:
            try:
                detail = json.loads(e.read()).get("detail", e.reason)
            except (ValueError, AttributeError):
                detail = e.reason
            retry = e.headers.get("Retry-After")
            raise ServerError(f"{self.url}: {e.code} {detail}", e.code, int(retry) if retry and retry.isdigit() else None) from None
        except (urllib.error.URLError, OSError) as e:
            reason = getattr(e, "reason", e)
            raise ServerError(f"{self.url}: no ikmo server answers ({reason}); start one with `ikmo serve`") from None

    def _json(self, path: str, body: dict[str, Any] | None = None, method: str | None = None) -> dict[str, Any]:
        with self._open(path, body, method=method) as response:
            return json.loads(response.read())

    def cancel(self, job_id: str) -> dict[str, Any]:
        """Cancel a job (``DELETE /jobs/{id}``); its status after."""
        return self._json(f"/jobs/{job_id}", method="DELETE")

    def health(self) -> dict[str, Any]:
        return self._json("/health")

    def submit(self, spec: dict[str, Any], **options: Any) -> dict[str, Any]:
        """Queue a job; its status with the ``events`` and ``result`` URLs."""
        return self._json("/jobs", {"spec": spec, **options})

    def events(self, job_id: str) -> Iterator[tuple[str, dict[str, Any]]]:
        """The job's server-sent events as ``(event, status)`` until it is done, failed or cancelled."""
        with self._open(f"/jobs/{job_id}/events", timeout=max(self.timeout, 60.0)) as response:
            event, data = "message", ""
            for raw in response:
                line = raw.decode().rstrip("\r\n")
                if line.startswith("event:"):
                    event = line[6:].strip()
                elif line.startswith("data:"):
                    data += line[5:].strip()
                elif line == "" and data:
                    yield event, json.loads(data)
                    if event in ("done", "failed", "cancelled"):
                        return
                    event, data = "message", ""

    def result(self, job_id: str, samples: int) -> list[MotionFile]:
        motions = []
        for i in range(samples):
            with self._open(f"/jobs/{job_id}/result?format=npz&sample={i}") as response:
                motions.append(MotionFile.from_bytes(response.read(), where=f"{self.url} job {job_id} sample {i}"))
        return motions

    def generate(
        self, spec: dict[str, Any], *, progress: Callable[[dict[str, Any]], None] | None = None, **options: Any
    ) -> list[MotionFile]:
        """Submit, follow the progress stream, fetch every sample."""
        job = self.submit(spec, **options)
        final: dict[str, Any] = job
        for event, status in self.events(job["id"]):
            final = status
            if progress is not None:
                progress(status)
            if event == "failed":
                raise ServerError(f"{self.url}: generation failed: {status.get('error', 'unknown error')}")
            if event == "cancelled":
                raise ServerError(f"{self.url}: job {job['id']} was cancelled")
        if final.get("state") != "done":
            raise ServerError(f"{self.url}: the progress stream of job {job['id']} ended while it was {final.get('state')}")
        return self.result(job["id"], int(options.get("samples", 1)))
