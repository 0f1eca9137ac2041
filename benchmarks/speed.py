"""Interactive speed, measured side by side in one run on one build: the README's motion (a 2 m
circle, arms raised at frame 60, a kick at frame 140; 196 frames) with the default schedule and
with the full one (100 steps, the previous default; ``ikmo.schedules``), the latency of
``ikmo serve`` (cold start, p50/p95 per request) and the throughput at batch 1, 8 and 64.

    python -m benchmarks.speed [--steps N] [--repeat 5] [--requests 20] [--batches 1 8 64] [--threads 2]
                               [--quality FAST_RESULTS FULL_RESULTS]
    python -m benchmarks.speed --against CHECKPOINT [--repeat 9]   # two models, the default schedule

``--steps`` times the default schedule with another step count. ``--quality`` prints the
paired comparison of two ``ikmo eval`` runs of the default protocol (``ikmo eval`` and
``ikmo eval --schedule full``): both rows, the difference's interval and each metric's margin.

Times are wall seconds of the whole call a user makes (sampling, Motion Optimization, foot
planting, finishing); the two schedules alternate run by run so a slow spell hits both.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch
from rich.console import Console
from rich.table import Table

from ikmo.generate import build_spec, options_from_flags
from ikmo.pipeline import GenerationOptions, IKMoPipeline
from ikmo.schedules import get_schedule

PROMPT = "a person walks in a circle"
TRAJECTORY = "circle:radius=2"
KEYFRAMES = ("pose:arms-up@60", "pose:kick-right@140")


def readme_spec():
    return build_spec(PROMPT, trajectory=TRAJECTORY, keyframes=KEYFRAMES)


def options(schedule: str | None = None, steps: int | None = None) -> GenerationOptions:
    """``ikmo generate``'s options for a named schedule (None: the default), ``steps`` replacing its step count."""
    return options_from_flags(steps=steps, guidance_scale=2.5, seed=0, controlnet=True, optimization=True, tau=None, progress=False,
                              schedule=schedule)  # fmt: skip


def alternate(pipe: IKMoPipeline | dict[str, IKMoPipeline], spec, schedules: dict[str, GenerationOptions], repeat: int) -> dict[str, list[float]]:
    """Seconds per call of each schedule, the schedules taking turns (after one warm-up each);
    ``pipe`` may name a pipeline per schedule (two models timed side by side)."""
    pipes = pipe if isinstance(pipe, dict) else dict.fromkeys(schedules, pipe)
    times: dict[str, list[float]] = {name: [] for name in schedules}
    for name, opts in schedules.items():
        pipes[name].generate_spec(spec, options=opts)
    for r in range(repeat):
        names = list(schedules)[r % len(schedules) :] + list(schedules)[: r % len(schedules)]
        for name in names:
            start = time.perf_counter()
            pipes[name].generate_spec(spec, options=schedules[name])
            times[name].append(time.perf_counter() - start)
    return times


def against(model: str, spec, repeat: int, console: Console) -> dict:
    """The default schedule with the shipped model and with the checkpoint ``model``, taking turns."""
    from ikmo.model.checkpoint import Checkpoint

    pipes = {"shipped": IKMoPipeline.from_pretrained(), model: IKMoPipeline(Checkpoint.load(model))}
    times = alternate(pipes, spec, dict.fromkeys(pipes, options()), repeat)
    shipped, other = (statistics.median(times[n]) for n in pipes)
    for name, ts in times.items():
        console.print(f"{name}: median {statistics.median(ts):.3f} s ({' '.join(f'{t:.2f}' for t in ts)})")
    console.print(f"{model} takes [bold]{other / shipped:.2f}x[/] the shipped model's time per motion")
    return {"seconds": times, "ratio": other / shipped}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def serve_latency(spec_json: dict, requests: int, threads: int, steps: int | None = None) -> tuple[float, list[float]]:
    """Cold start of ``ikmo serve`` (process start to the first answered /health) and the
    seconds of each ``POST /jobs`` → events → result round trip after one warm-up."""
    from ikmo.serve.client import ServeClient, ServerError

    port = _free_port()
    start = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "ikmo.cli", "serve", "--port", str(port), "--quiet", "--threads", str(threads)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ}, text=True,
    )  # fmt: skip
    client = ServeClient(f"http://127.0.0.1:{port}", timeout=5)
    try:
        while True:
            try:
                client.health()
                break
            except ServerError:
                if proc.poll() is not None:
                    raise SystemExit(f"ikmo serve exited: {proc.stderr.read() if proc.stderr else ''}") from None
                time.sleep(0.05)
        cold = time.perf_counter() - start
        client.generate(spec_json, steps=steps)
        latencies = []
        for _ in range(requests):
            t0 = time.perf_counter()
            client.generate(spec_json, steps=steps)
            latencies.append(time.perf_counter() - t0)
        return cold, latencies
    finally:
        proc.terminate()
        proc.wait(30)


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    k = (len(ordered) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (k - lo)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5, help="runs per schedule (median)")
    ap.add_argument("--requests", type=int, default=20, help="requests through ikmo serve")
    ap.add_argument("--batches", type=int, nargs="*", default=[1, 8, 64])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=None, help="the default schedule with this step count, timed against the full one")
    ap.add_argument("--quality", nargs=2, metavar=("FAST", "FULL"), default=None,
                    help="results folders of `ikmo eval` and `ikmo eval --schedule full` to compare")
    ap.add_argument("--json", default=None, help="also write the numbers to this file")
    ap.add_argument("--against", default=None, metavar="MODEL",
                    help="only time the default schedule with the shipped model against this checkpoint, taking turns")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    console = Console()
    spec = readme_spec()
    if args.against:
        numbers = against(args.against, spec, args.repeat, console)
        if args.json:
            from ikmo.utils.atomic import write_text_atomic

            write_text_atomic(args.json, json.dumps(numbers, indent=2) + "\n")
        return
    pipe = IKMoPipeline.from_pretrained()
    if args.quality:
        from ikmo.eval.compare import compare_runs, render

        fast_dir, full_dir = (Path(p) for p in args.quality)
        console.print(render(compare_runs(fast_dir, full_dir), fast_dir, full_dir, "ours"), markup=False, highlight=False)
    fast, full = get_schedule(None), get_schedule("full")
    default_steps = args.steps or fast.steps
    label = "candidate" if args.steps else "default"
    fast_label = f"{label}: {fast.name}, {default_steps} steps" + ("" if args.steps else f" ({fast.summary})")
    schedules = {fast_label: options(steps=args.steps), f"{full.name}: {full.summary}": options(full.name)}
    times = alternate(pipe, spec, schedules, args.repeat)
    fast_s, slow_s = (statistics.median(times[n]) for n in schedules)
    table = Table(title=f"the README's motion ({spec.length} frames, circle + 2 keyframes), {args.threads} threads, median of {args.repeat}")
    for col in ("schedule", "seconds per motion", "runs"):
        table.add_column(col)
    for name, ts in times.items():
        table.add_row(name, f"{statistics.median(ts):.3f}", " ".join(f"{t:.2f}" for t in ts))
    console.print(table)
    console.print(f"speed-up of the {label} over the full schedule: [bold]{slow_s / fast_s:.1f}x[/]")
    numbers: dict = {"default_steps": default_steps, "seconds": times, "speedup": slow_s / fast_s}

    if args.requests:
        cold, lat = serve_latency(spec.model_dump(mode="json"), args.requests, args.threads, args.steps)
        console.print(f"ikmo serve: cold start {cold:.2f} s; {len(lat)} requests: p50 {percentile(lat, 0.5):.3f} s, p95 {percentile(lat, 0.95):.3f} s")
        numbers["serve"] = {"cold_start_s": cold, "latencies_s": lat}

    if args.batches:
        table = Table(title=f"throughput of the {label} schedule ({default_steps} steps, the README's motion)")
        for col in ("batch", "seconds", "motions per second"):
            table.add_column(col)
        numbers["throughput"] = {}
        for batch in args.batches:
            start = time.perf_counter()
            pipe.generate_spec(spec, samples=batch, options=options(steps=args.steps))
            secs = time.perf_counter() - start
            table.add_row(str(batch), f"{secs:.2f}", f"{batch / secs:.2f}")
            numbers["throughput"][batch] = batch / secs
        console.print(table)
    if args.json:
        from ikmo.utils.atomic import write_text_atomic

        write_text_atomic(args.json, json.dumps(numbers, indent=2) + "\n")


if __name__ == "__main__":
    main()
