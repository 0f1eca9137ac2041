"""Python front of the Rust viewer ``ikmo-viewer``: finds the binary and runs it.

``ikmo render IN -o out.png`` draws the paper's figure (keyframes purple, the other frames as
fading grey ghosts, the target trajectory as a green curve on the ground) without a display,
through a software graphics adapter; ``--video out.mp4`` encodes the animation with ffmpeg.
``ikmo view IN [IN2]`` opens the interactive viewer. :func:`render_png` is the library call.

The binary is looked up in ``$IKMO_VIEWER``, then on ``PATH``, then in the source checkout's
``target/release`` and ``target/debug``. Build it with ``cargo build --release -p ikmo-viewer``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

import typer

from ikmo.errors import DataError, IkmoError, MissingResourceError

ENV_VAR = "IKMO_VIEWER"
BINARY = "ikmo-viewer"
BUILD_HINT = "cargo build --release -p ikmo-viewer"

# Exit status of the binary for bad input files or options (see crates/ikmo-viewer/src/error.rs).
EXIT_BAD_INPUT = 2


def _repo_root() -> Path:
    return Path(__file__).resolve().parents[2]


def find_viewer() -> Path:
    """The ``ikmo-viewer`` binary: ``$IKMO_VIEWER``, ``PATH``, then ``target/{release,debug}``."""
    looked: list[str] = []
    if env := os.environ.get(ENV_VAR):
        path = Path(env)
        if path.is_file() and os.access(path, os.X_OK):
            return path
        raise MissingResourceError(f"${ENV_VAR} is {env!r}, which is not an executable file")
    looked.append(f"${ENV_VAR} (unset)")
    if found := shutil.which(BINARY):
        return Path(found)
    looked.append("PATH")
    root = _repo_root()
    name = BINARY + (".exe" if os.name == "nt" else "")
    for profile in ("release", "debug"):
        candidate = root / "target" / profile / name
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
        looked.append(str(candidate))
    raise MissingResourceError(
        f"the {BINARY} binary was not found (looked in {', '.join(looked)}). Build it with "
        f"`{BUILD_HINT}` in {root} (headless rendering also needs Mesa's software Vulkan driver: "
        f"`apt-get install mesa-vulkan-drivers`), or point ${ENV_VAR} at it."
    )


def _flag_args(
    *,
    frames: str | Sequence[int] | None = None,
    onion: bool = False,
    ghosts: int | None = None,
    highlight: str | Sequence[int] | None = None,
    trajectory: bool = True,
    root_path: bool = True,
    shadows: bool = True,
    view: tuple[float, float] | None = None,
    zoom: float | None = None,
    labels: Sequence[str] = (),
    caption: bool = False,
    trail: int | None = None,
    key_targets: bool = False,
    units_per_metre: float | None = None,
    skeleton: str | None = None,
    fps: float | None = None,
) -> list[str]:
    """Keyword options as ``ikmo-viewer`` flags (shared by render and view)."""

    def selection(v: str | Sequence[int]) -> str:
        return v if isinstance(v, str) else ",".join(str(int(i)) for i in v)

    args: list[str] = []
    if frames is not None:
        args += ["--frames", selection(frames)]
    if onion:
        args.append("--onion")
    if ghosts is not None:
        args += ["--ghosts", str(int(ghosts))]
    if highlight is not None:
        args += ["--highlight", selection(highlight)]
    if not trajectory:
        args.append("--no-trajectory")
    if not root_path:
        args.append("--no-root-path")
    if not shadows:
        args.append("--no-shadows")
    if view is not None:
        args += ["--view", f"{float(view[0])},{float(view[1])}"]
    if zoom is not None:
        args += ["--zoom", str(float(zoom))]
    for label in labels:
        args += ["--label", label]
    if caption:
        args.append("--caption")
    if trail is not None:
        args += ["--trail", str(int(trail))]
    if key_targets:
        args.append("--key-targets")
    if units_per_metre is not None:
        args += ["--units-per-metre", str(float(units_per_metre))]
    if skeleton is not None:
        args += ["--skeleton", skeleton]
    if fps is not None:
        args += ["--fps", str(float(fps))]
    return args


def _run(args: list[str], timeout: float | None) -> subprocess.CompletedProcess[str]:
    """Runs the viewer; a failure becomes the ikmo error that fits its exit status."""
    cmd = [str(find_viewer()), *args]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired as e:
        raise IkmoError(f"{BINARY} did not finish within {timeout} s: {' '.join(cmd)}") from e
    if done.returncode != 0:
        message = done.stderr.strip().removeprefix(f"{BINARY}: error: ") or f"exit status {done.returncode}"
        if done.returncode == EXIT_BAD_INPUT:
            raise DataError(message)
        if "adapter" in message or "ffmpeg" in message:
            raise MissingResourceError(message)
        raise IkmoError(f"{BINARY} failed: {message}")
    return done


def render_png(
    path_in: str | os.PathLike[str],
    path_out: str | os.PathLike[str],
    *,
    second: str | os.PathLike[str] | None = None,
    size: tuple[int, int] = (1280, 720),
    gpu: bool = False,
    timeout: float | None = 600.0,
    **opts: object,
) -> Path:
    """Renders ``path_in`` (and ``second`` beside it) as the paper's figure into ``path_out``.

    ``opts`` are the viewer's figure options: ``frames`` (``"a:b:step"`` or a list), ``onion``,
    ``ghosts``, ``highlight``, ``trajectory``/``root_path``/``shadows`` (bools), ``view``
    (azimuth, elevation in degrees), ``zoom``, ``labels``, ``caption``, ``key_targets``, ``units_per_metre``,
    ``skeleton``, ``fps``. Written atomically; raises :class:`~ikmo.errors.DataError` for a bad
    input file and :class:`~ikmo.errors.MissingResourceError` when the binary or a graphics
    adapter is missing.
    """
    out = Path(path_out)
    inputs = [str(path_in)] + ([str(second)] if second is not None else [])
    args = ["render", *inputs, "-o", str(out), "--size", f"{int(size[0])}x{int(size[1])}", "--quiet"]
    if gpu:
        args.append("--gpu")
    args += _flag_args(**opts)  # type: ignore[arg-type]
    _run(args, timeout)
    return out


def render_video(
    path_in: str | os.PathLike[str],
    path_out: str | os.PathLike[str],
    *,
    second: str | os.PathLike[str] | None = None,
    size: tuple[int, int] = (1280, 720),
    gpu: bool = False,
    timeout: float | None = 1800.0,
    **opts: object,
) -> Path:
    """Renders the animation of ``path_in`` as a video (format from the extension) through ffmpeg."""
    out = Path(path_out)
    inputs = [str(path_in)] + ([str(second)] if second is not None else [])
    args = ["render", *inputs, "--video", str(out), "--size", f"{int(size[0])}x{int(size[1])}", "--quiet"]
    if gpu:
        args.append("--gpu")
    args += _flag_args(**opts)  # type: ignore[arg-type]
    _run(args, timeout)
    return out


def _passthrough(args: list[str]) -> None:
    """Runs the viewer with the terminal attached and exits with its status."""
    try:
        binary = find_viewer()
    except MissingResourceError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(1) from None
    code = subprocess.call([str(binary), *args])
    if code != 0:
        raise typer.Exit(code)


_PASS = {"allow_extra_args": True, "ignore_unknown_options": True}


def register(app: typer.Typer) -> None:
    """Adds ``ikmo render`` and ``ikmo view``."""

    @app.command("render", context_settings=_PASS)
    def render_cmd(
        ctx: typer.Context,
        inputs: list[str] = typer.Argument(
            ...,
            help="Motion file(s) (.npz, joints/features .npy, .bvh; two side by side), then any other "
            "`ikmo-viewer render` option (see `ikmo-viewer render --help`).",
        ),
        output: Path | None = typer.Option(None, "-o", "--output", help="Output PNG."),
        video: Path | None = typer.Option(
            None, "--video", help="Output video (.mp4, .webm, .gif) via ffmpeg."
        ),
        frames: str | None = typer.Option(
            None, help="Frames to draw, as slices or lists: 0:196:14, 10:50, 0,60,120."
        ),
        onion: bool = typer.Option(False, "--onion", help="Earlier frames more transparent."),
        size: str = typer.Option("1280x720", help="Image size WxH."),
    ) -> None:
        """Render the paper-style figure (PNG) or a video without a display (runs ikmo-viewer)."""
        # Unknown options land among the inputs, in order; they pass through unchanged.
        args = ["render", *inputs]
        if output is not None:
            args += ["-o", str(output)]
        if video is not None:
            args += ["--video", str(video)]
        if frames is not None:
            args += ["--frames", frames]
        if onion:
            args.append("--onion")
        args += ["--size", size, *ctx.args]
        _passthrough(args)

    @app.command("view", context_settings=_PASS)
    def view_cmd(
        ctx: typer.Context,
        inputs: list[str] = typer.Argument(
            ..., help="Motion file(s), two side by side, then any other `ikmo-viewer view` option."
        ),
        onion: bool = typer.Option(False, "--onion", help="Start with the onion skin on."),
    ) -> None:
        """Open the interactive viewer: orbit/pan/zoom, play/scrub, onion skin, side by side."""
        args = ["view", *inputs]
        if onion:
            args.append("--onion")
        _passthrough([*args, *ctx.args])
