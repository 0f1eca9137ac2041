"""``ikmo serve``: load the model once and answer generation requests over local HTTP."""

from __future__ import annotations

import time
from pathlib import Path

import typer

STARTED = time.time()  # the command's start, for the cold-start time it prints


def serve(
    host: str = typer.Option("127.0.0.1", "--host", help="Address to bind (127.0.0.1: this machine only)."),
    port: int = typer.Option(8765, "--port", min=1, max=65535),
    model: Path = typer.Option(None, "--model", "-m", help="Checkpoint folder (default: the shipped model)."),
    variant: str = typer.Option(None, "--variant", help="A ControlNet variant stored with the checkpoint."),
    queue: int = typer.Option(4, "--queue", min=1, max=256, help="Requests that may wait; more get 503 + Retry-After."),
    max_body_mb: float = typer.Option(4.0, "--max-body-mb", min=0.01, help="Largest request body, in MiB."),
    allow_host: list[str] = typer.Option([], "--allow-host", help="Another Host name to answer (repeatable; '*' for any)."),
    threads: int = typer.Option(0, "--threads", help="CPU threads for the model (0: default)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No request log."),
) -> None:
    """Serve the model at http://HOST:PORT (POST /generate, POST /jobs, GET /health; docs at /docs)."""
    from rich.console import Console

    from ikmo.errors import IkmoError, print_error

    console = Console(stderr=True, soft_wrap=True)
    try:
        import uvicorn

        from ikmo.generate import load_pipeline, set_threads
        from ikmo.serve.app import ServeSettings, create_app, pipeline_runner
        from ikmo.serve.guard import LOCAL_HOSTS

        set_threads(threads)
        pipeline = load_pipeline(model, variant)
        hosts = (*LOCAL_HOSTS, *allow_host, *(() if host in ("0.0.0.0", "::") else (host,)))
        if host not in LOCAL_HOSTS and not quiet:
            console.print(f"[yellow]note:[/] binding {host} makes the server reachable from other machines; it has no authentication")
        settings = ServeSettings(allowed_hosts=hosts, max_body=int(max_body_mb * 1024 * 1024), queue=queue)
        info = {
            "model": str(pipeline.ckpt.meta.get("source", "")) or pipeline.ckpt.kind,
            "variant": pipeline.ckpt.meta.get("variant"),
            "skeleton": pipeline.skeleton.name,
            "fps": pipeline.skeleton.fps,
            "max_frames": pipeline.ckpt.model_cfg.max_frames,
        }
        app = create_app(pipeline_runner(pipeline), settings, info=info)
    except (IkmoError, ValueError, FileNotFoundError, ImportError) as e:
        print_error(e)
        raise typer.Exit(2) from None
    console.print(f"ikmo serve: ready in {time.time() - STARTED:.1f} s on http://{host}:{port}  (Ctrl-C stops)")
    uvicorn.run(app, host=host, port=port, log_level="warning" if quiet else "info", access_log=not quiet)


def register(app: typer.Typer) -> None:
    app.command("serve")(serve)
