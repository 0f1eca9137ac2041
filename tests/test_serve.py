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
    proc = subprocess.Popen([sys.executable, "-m", "ikmo.cli", "serve", "--port", str(port), "--queue", "2"],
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
    assert health["skeleton"] == "humanml3d" and health["queue"]["capacity"] == 2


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
