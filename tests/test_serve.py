"""``ikmo serve``: the motions it sends equal the library's; bad requests get 4xx with the
reason and never stop the server; the Host/Origin guard, the body cap and the bounded queue."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ikmo.cli import app as cli_app
from ikmo.generate import build_spec
from ikmo.motion_file import MotionFile
from ikmo.pipeline import GenerationOptions, IKMoPipeline

fastapi_testclient = pytest.importorskip("fastapi.testclient")
from ikmo.serve import ServeClient, ServerError, ServeSettings, create_app, pipeline_runner  # noqa: E402

LOCAL = "http://127.0.0.1:8765"
STEPS = 4  # a short chain: these tests check the transport, not the sampler
QUEUE = 4  # waiting places of the real server process


@pytest.fixture(scope="module")
def pipeline() -> IKMoPipeline:
    return IKMoPipeline.from_pretrained()


@pytest.fixture(scope="module")
def spec_json() -> dict:
    spec = build_spec("a person walks forward", trajectory="line:length=2", keyframes=["pose:t-pose@30"], length=60)
    return spec.model_dump(mode="json")


@pytest.fixture(scope="module")
def client(pipeline):
    with fastapi_testclient.TestClient(create_app(pipeline_runner(pipeline)), base_url=LOCAL) as c:
        yield c


def test_generate_returns_the_librarys_motion(client, pipeline, spec_json) -> None:
    from ikmo.serve.request import GenerateRequest

    res = client.post("/generate", json={"spec": spec_json, "steps": STEPS, "seed": 3, "samples": 2}, params={"sample": 1})
    assert res.status_code == 200, res.text
    assert res.headers["content-type"] == "application/x-npz" and res.headers["x-ikmo-samples"] == "2"
    served = MotionFile.from_bytes(res.content)
    request, spec = GenerateRequest.parse({"spec": spec_json, "steps": STEPS, "seed": 3, "samples": 2})
    local = pipeline.generate_spec(spec, samples=2, options=request.options())[1]
    assert np.array_equal(served.joints, local.joints)
    assert np.array_equal(served.features, local.features)
    assert served.meta["seed"] == 4 and served.meta["steps"] == STEPS
    assert np.abs(served.joints[served.traj_mask, 0] - served.traj[served.traj_mask]).max() < 1e-3  # finished: on its path (to a millimetre)


def test_a_bare_spec_and_json_output(client, spec_json) -> None:
    res = client.post("/generate", json={**spec_json}, params={"format": "json"})
    assert res.status_code == 200, res.text
    (motion,) = res.json()["motions"]
    assert np.asarray(motion["joints"]).shape == (60, 22, 3) and motion["meta"]["steps"] == GenerationOptions.steps


def test_progress_stream_and_status(client, spec_json) -> None:
    job = client.post("/jobs", json={"spec": spec_json, "steps": STEPS})
    assert job.status_code == 202, job.text
    body = job.json()
    assert body["state"] in ("queued", "running") and body["events"] == f"/jobs/{body['id']}/events"
    events = []
    with client.stream("GET", body["events"]) as stream:
        assert stream.headers["content-type"].startswith("text/event-stream")
        event = None
        for line in stream.iter_lines():
            if line.startswith("event:"):
                event = line[6:].strip()
            elif line.startswith("data:"):
                events.append((event, json.loads(line[5:])))
    assert events[-1][0] == "done" and events[-1][1]["progress"] == 1.0
    steps = [s["step"] for e, s in events if e == "status" and s["steps"]]
    assert steps == sorted(steps) and steps[-1] == STEPS
    status = client.get(body["status"]).json()
    assert status["state"] == "done" and status["seconds"] > 0


@pytest.mark.parametrize(
    ("body", "words"),
    [
        ({"prompt": "walk", "length": 1500}, "length"),
        ({"spec": {"prompt": "walk", "length": 60}, "steps": 0}, "steps"),
        ({"spec": {"prompt": "walk", "length": 60}, "stepz": 10}, "stepz"),
        ({"spec": {"prompt": "walk", "length": 60}, "samples": 99}, "samples"),
        ({"spec": {"prompt": "walk", "length": 60}, "smoothing": -1}, "smoothing"),
        ([1, 2], "JSON object"),
    ],
)
def test_bad_requests_are_422_with_the_reason(client, body, words) -> None:
    res = client.post("/generate", json=body)
    assert res.status_code == 422, res.text
    assert words in res.json()["detail"]
    assert client.get("/health").json()["status"] == "ok"


def test_not_json_and_unknown_jobs(client) -> None:
    res = client.post("/jobs", content=b"{not json", headers={"content-type": "application/json"})
    assert res.status_code == 422 and "not JSON" in res.json()["detail"]
    assert client.get("/jobs/nope").status_code == 404
    assert client.get("/jobs/nope/result").status_code == 404


def test_host_and_origin_guard(client) -> None:
    assert client.get("/health", headers={"host": "evil.example:8765"}).status_code == 403
    assert client.get("/health", headers={"host": "localhost:8765"}).status_code == 200
    assert client.get("/health", headers={"host": "[::1]:8765"}).status_code == 200
    res = client.get("/health", headers={"origin": "http://evil.example"})
    assert res.status_code == 403 and "origin" in res.json()["detail"]
    assert client.get("/health", headers={"origin": "null"}).status_code == 403
    assert client.get("/health", headers={"origin": "http://localhost:3000"}).status_code == 200


def test_body_limit() -> None:
    app = create_app(lambda *a: [], ServeSettings(max_body=1000))
    with fastapi_testclient.TestClient(app, base_url=LOCAL) as c:
        res = c.post("/jobs", content=b"x" * 2000, headers={"content-type": "application/json"})
        assert res.status_code == 413 and "1000" in res.json()["detail"]

        def chunks():
            for _ in range(4):
                yield b"y" * 400

        assert c.post("/jobs", content=chunks(), headers={"content-type": "application/json"}).status_code == 413
        assert c.get("/health").status_code == 200


def test_busy_server_answers_503_with_retry_after(spec_json) -> None:
    release = threading.Event()
    started = threading.Event()

    def slow(request, spec, report):
        started.set()
        release.wait(30)
        report(1, 1)
        return [MotionFile(joints=np.zeros((spec.length, 22, 3), np.float32))]

    with fastapi_testclient.TestClient(create_app(slow, ServeSettings(queue=1)), base_url=LOCAL) as c:
        first = c.post("/jobs", json=spec_json)
        assert first.status_code == 202 and started.wait(10)
        second = c.post("/jobs", json=spec_json)  # waits: the one place
        assert second.status_code == 202 and second.json()["position"] == 1
        third = c.post("/jobs", json=spec_json)
        assert third.status_code == 503, third.text
        assert int(third.headers["retry-after"]) >= 1 and "busy" in third.json()["detail"]
        assert c.get(first.json()["result"]).status_code == 409  # not done yet
        release.set()
        for job in (first, second):
            deadline = time.time() + 10
            while c.get(job.json()["status"]).json()["state"] != "done" and time.time() < deadline:
                time.sleep(0.05)
            assert c.get(job.json()["result"]).status_code == 200


def test_a_failing_request_does_not_stop_the_server(spec_json) -> None:
    calls = []

    def flaky(request, spec, report):
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("out of memory")
        return [MotionFile(joints=np.zeros((spec.length, 22, 3), np.float32))]

    with fastapi_testclient.TestClient(create_app(flaky), base_url=LOCAL) as c:
        res = c.post("/generate", json=spec_json)
        assert res.status_code == 500 and "RuntimeError: out of memory" in res.json()["detail"]
        assert c.post("/generate", json=spec_json).status_code == 200


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server():
    """A real ``ikmo serve`` process (uvicorn) on a free port."""
    port = _free_port()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "ikmo.cli", "serve", "--port", str(port), "--queue", str(QUEUE)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True)  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    client = ServeClient(url, timeout=5)
    deadline = time.time() + 120
    while True:
        try:
            client.health()
            break
        except ServerError:
            if proc.poll() is not None or time.time() > deadline:
                proc.kill()
                pytest.fail(f"ikmo serve did not start:\n{proc.stdout.read() if proc.stdout else ''}")
            time.sleep(0.2)
    yield url
    proc.terminate()
    proc.wait(30)


def test_generate_cli_through_a_real_server(server, tmp_path: Path) -> None:
    args = ["generate", "--quiet", "--text", "a person walks forward", "--trajectory", "line:length=2",
            "--keyframe", "pose:t-pose@30", "--length", "60", "--steps", str(STEPS), "--seed", "5"]  # fmt: skip
    runner = CliRunner()
    res = runner.invoke(cli_app, [*args, "--server", server, "-o", str(tmp_path / "remote.npz"), "--bvh", str(tmp_path / "remote.bvh")])
    assert res.exit_code == 0, res.output
    res = runner.invoke(cli_app, [*args, "-o", str(tmp_path / "local.npz")])
    assert res.exit_code == 0, res.output
    remote, local = MotionFile.load(tmp_path / "remote.npz"), MotionFile.load(tmp_path / "local.npz")
    assert np.array_equal(remote.joints, local.joints)
    assert (tmp_path / "remote.bvh").read_text().startswith("HIERARCHY")
    health = ServeClient(server).health()
    assert health["skeleton"] == "humanml3d" and health["queue"]["capacity"] == QUEUE


def test_generate_cli_reports_server_errors(server, tmp_path: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(cli_app, ["generate", "--text", "walk", "--server", server, "--steps", "2000", "-o", str(tmp_path / "x.npz")])
    assert res.exit_code == 2 and "steps" in res.output and "422" in res.output
    assert not (tmp_path / "x.npz").exists()
    port = _free_port()
    res = runner.invoke(cli_app, ["generate", "--text", "walk", "--server", f"http://127.0.0.1:{port}", "-o", str(tmp_path / "y.npz")])
    assert res.exit_code == 2 and "no ikmo server answers" in res.output


def test_image_keyframes_are_estimated_and_placed_on_the_path(client, spec_json, tmp_path) -> None:
    """The Blender add-on sends image files' bytes; any keyframe source file works the same way
    (a pose file here: the photo estimators are tested on their own)."""
    import base64

    from ikmo.agents.poses import library_pose

    np.save(tmp_path / "arms.npy", library_pose("arms-up"))
    data = base64.b64encode((tmp_path / "arms.npy").read_bytes()).decode()
    body = {"spec": {**spec_json, "keyframes": []}, "steps": STEPS, "images": [{"frame": 45, "name": "arms.npy", "data": data}]}
    res = client.post("/generate", json=body)
    assert res.status_code == 200, res.text
    m = MotionFile.from_bytes(res.content)
    assert m.pose_mask[45] and m.pose_mask.sum() == 1
    want = library_pose("arms-up")
    got = m.joints[45] - m.joints[45, :1]
    assert abs(got[:, 1] - (want[:, 1] - want[0, 1])).max() < 0.02  # the pose's heights, met
    assert any("arms.npy" in s for s in m.meta["spec"]["provenance"]["inputs"])
    bad = client.post("/generate", json={**body, "images": [{"frame": 45, "name": "x.jpg", "data": "not base64!"}]})
    assert bad.status_code == 422 and "base64" in bad.json()["detail"]


# The real server process, reached over a socket by plain HTTP clients (http.client, urllib).


def _raw(url: str, method: str, path: str, body: bytes = b"", headers: dict[str, str] | None = None) -> tuple[int, dict, dict]:
    """``(status, JSON body, headers)`` of one request sent as bytes (malformed ones too)."""
    import http.client
    from urllib.parse import urlsplit

    parts = urlsplit(url)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=120)
    try:
        conn.request(method, path, body=body, headers={"Content-Type": "application/json", **(headers or {})})
        res = conn.getresponse()
        data = res.read()
        try:
            payload = json.loads(data)
        except ValueError:
            payload = {"bytes": len(data)}
        return res.status, payload, {k.lower(): v for k, v in res.getheaders()}
    finally:
        conn.close()


def _wait_for(predicate, seconds: float = 60.0, every: float = 0.05) -> bool:
    deadline = time.time() + seconds
    while time.time() < deadline:
        if predicate():
            return True
        time.sleep(every)
    return False


def _idle(url: str) -> bool:
    q = ServeClient(url).health()["queue"]
    return q["waiting"] == 0 and q["running"] == 0


def _on_its_path(m: MotionFile) -> float:
    return float(np.abs(m.joints[m.traj_mask, 0] - m.traj[m.traj_mask]).max())


@pytest.mark.parametrize(
    ("body", "headers", "status", "words"),
    [
        (b"{not json", {}, 422, "not JSON"),
        (json.dumps({"spec": {"prompt": "walk", "length": 60}, "stepz": 10}).encode(), {}, 422, "stepz"),
        (json.dumps({"spec": {"prompt": "walk", "length": 60}, "schedule": "slow"}).encode(), {}, 422, "schedule"),
        (json.dumps({"prompt": "walk", "length": 5000}).encode(), {}, 422, "length"),
        (b"[" + b"0," * (3 * 1024 * 1024) + b"0]", {}, 413, "limit"),
        (json.dumps({"prompt": "walk", "length": 60}).encode(), {"Host": "evil.example"}, 403, "host"),
    ],
    ids=["malformed-json", "wrong-schema", "unknown-schedule", "5000-frames", "oversize-body", "foreign-host"],
)
def test_the_real_server_refuses_bad_requests_with_the_reason(server, body, headers, status, words) -> None:
    code, payload, _ = _raw(server, "POST", "/generate", body, headers)
    assert code == status, payload
    assert words in payload["detail"]
    assert ServeClient(server).health()["status"] == "ok"


def test_twenty_concurrent_requests_on_a_queue_of_four(server, spec_json) -> None:
    """Every request is answered, 200 or 503 with Retry-After; at least the queued ones come
    back as motions on their path; none is lost and the server is idle and healthy after."""
    assert _wait_for(lambda: _idle(server))
    answers: dict[int, tuple[int, bytes, dict]] = {}

    def ask(i: int) -> None:
        import urllib.error
        import urllib.request

        req = urllib.request.Request(f"{server}/generate", data=json.dumps({"spec": spec_json, "steps": STEPS, "seed": i}).encode(),
                                     headers={"Content-Type": "application/json"}, method="POST")  # fmt: skip
        try:
            with urllib.request.urlopen(req, timeout=300) as res:
                answers[i] = (res.status, res.read(), {k.lower(): v for k, v in res.headers.items()})
        except urllib.error.HTTPError as e:
            answers[i] = (e.code, e.read(), {k.lower(): v for k, v in e.headers.items()})

    threads = [threading.Thread(target=ask, args=(i,)) for i in range(20)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(300)
    assert sorted(answers) == list(range(20)), "a request got no answer"
    codes = [answers[i][0] for i in range(20)]
    assert set(codes) <= {200, 503}, codes
    done = [i for i in range(20) if codes[i] == 200]
    assert len(done) >= QUEUE, codes
    for i in done:
        m = MotionFile.from_bytes(answers[i][1])
        assert m.meta["seed"] == i and np.isfinite(m.joints).all()
        assert _on_its_path(m) < 1e-3
    for i in range(20):
        if codes[i] == 503:
            assert int(answers[i][2]["retry-after"]) >= 1 and b"busy" in answers[i][1]
    assert _wait_for(lambda: _idle(server)) and ServeClient(server).health()["status"] == "ok"


def test_the_progress_stream_reports_every_step(server, spec_json) -> None:
    client = ServeClient(server)
    job = client.submit(spec_json, steps=6)
    events = list(client.events(job["id"]))
    steps = [s["step"] for e, s in events if e == "status" and s["state"] == "running" and s["step"] > 0]
    assert steps == sorted(steps) and steps[-1] == 6 and len(set(steps)) >= 3
    assert events[-1][0] == "done" and events[-1][1]["progress"] == 1.0


def test_cancelling_frees_the_place(server, spec_json) -> None:
    """A waiting job cancelled frees its place at once; a running one stops at its next step
    (a 1000-step job ends within seconds), and the jobs behind it run; a client that hangs
    up on POST /generate cancels its job."""
    client = ServeClient(server)
    assert _wait_for(lambda: _idle(server))
    long = client.submit(spec_json, steps=1000)
    assert _wait_for(lambda: client._json(long["status"])["step"] >= 1)
    waiting = [client.submit(spec_json, steps=STEPS, seed=i) for i in range(QUEUE)]
    with pytest.raises(ServerError) as full:
        client.submit(spec_json, steps=STEPS)
    assert full.value.status == 503
    assert client.cancel(waiting[1]["id"])["state"] == "cancelled"
    extra = client.submit(spec_json, steps=STEPS, seed=99)  # the freed place
    stopped = time.time()
    assert client.cancel(long["id"])["state"] == "running"  # stops at its next step
    assert _wait_for(lambda: client._json(long["status"])["state"] == "cancelled", 30)
    assert time.time() - stopped < 30 and client._json(long["status"])["step"] < 1000
    code, payload, _ = _raw(server, "GET", f"/jobs/{long['id']}/result")
    assert code == 410 and "cancelled" in payload["detail"]
    for job in (waiting[0], waiting[2], extra):
        assert _wait_for(lambda job=job: client._json(job["status"])["state"] == "done", 120)
    assert client._json(waiting[1]["status"])["state"] == "cancelled"

    import http.client
    from urllib.parse import urlsplit

    assert _wait_for(lambda: _idle(server), 120)
    parts = urlsplit(server)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=60)
    conn.request("POST", "/generate", body=json.dumps({"spec": spec_json, "steps": 1000}), headers={"Content-Type": "application/json"})
    assert _wait_for(lambda: client.health()["queue"]["running"] == 1, 30)
    conn.close()  # hang up
    assert _wait_for(lambda: _idle(server), 30), "the job of a client that hung up kept running"


def test_only_finished_motions_feed_the_busy_estimate() -> None:
    """A cancelled job's (long) time and a failed one's are not a generation's: the
    ``Retry-After`` estimate and ``seconds_per_job`` come from the jobs that finished."""
    from ikmo.serve.jobs import JobQueue

    jobs = JobQueue(capacity=1)
    try:
        def quick(report):
            time.sleep(0.05)
            return "motion"

        def stopped(report):
            time.sleep(1.0)
            report(1, 2)  # the cancel is seen here
            return "never"

        def broken(report):
            time.sleep(0.5)
            raise ValueError("bad spec")

        def finish(job):
            deadline = time.time() + 10
            while not job.done and time.time() < deadline:
                jobs.wait(job, job.version, 0.1)
            return job.state

        assert finish(jobs.submit(quick)) == "done"
        long = jobs.submit(stopped)
        while long.state != "running":
            time.sleep(0.01)
        jobs.cancel(long)
        assert finish(long) == "cancelled" and finish(jobs.submit(broken)) == "failed"
        assert 0.05 <= jobs.stats()["seconds_per_job"] < 0.5
    finally:
        jobs.close()
