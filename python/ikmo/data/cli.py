"""``ikmo data``: convert mocap, prepare the corpora, inspect and draw dataset folders."""

from __future__ import annotations

from pathlib import Path

import typer

data_app = typer.Typer(
    help="Motion data: HumanML3D/KIT folders, mocap → HumanML3D conversion, the open corpora.",
    no_args_is_help=True,
)


def _fail(e: Exception) -> None:
    from ikmo.errors import print_error

    print_error(e)
    raise typer.Exit(2)


def _parse_fps(values: list[str]) -> tuple[tuple[str, float], ...]:
    out = []
    for v in values:
        pattern, _, fps = v.rpartition("=")
        try:
            rate = float(fps)
        except ValueError:
            raise typer.BadParameter(f"{v!r}: expected FPS or GLOB=FPS (e.g. 60 or 'salsa/*.bvh=60')") from None
        if not rate > 0:
            raise typer.BadParameter(f"{v!r}: the frame rate must be positive")
        out.append((pattern or "*", rate))
    return tuple(out)


def _units(value: str | None) -> str | float | None:
    if value is None:
        return None
    try:
        return float(value)
    except ValueError:
        return value


def _summary(report) -> None:  # type: ignore[no-untyped-def]
    from rich.console import Console
    from rich.table import Table

    d = report.to_dict()
    console = Console()
    table = Table(title=f"converted into {report.out_dir}", show_header=False)
    for key in ("files_converted", "files_cached", "files_skipped", "clips", "mirrored_clips", "frames"):
        table.add_row(key.replace("_", " "), str(d[key]))
    table.add_row("splits", ", ".join(f"{k} {v}" for k, v in d["splits"].items()))
    table.add_row("worst decode error", f"{d['max_audit_error_m'] * 1000:.3f} mm")
    table.add_row("time", f"{d['seconds']:.1f} s")
    console.print(table)
    if report.skipped:
        skipped = Table(title="skipped files", show_lines=False)
        skipped.add_column("file")
        skipped.add_column("reason")
        for f in report.skipped:
            skipped.add_row(Path(f.source).name, f.reason)
        console.print(skipped)
    for w in d["warnings"]:
        console.print(f"[yellow]warning:[/] {w}")


@data_app.command("convert")
def convert_cmd(
    src: list[Path] = typer.Argument(..., help="BVH, AMC (ASF beside it) or .npy joint files, or folders of them"),
    out: Path = typer.Option(..., "-o", "--out", help="output HumanML3D-style folder"),
    mapping: str | None = typer.Option(None, "--mapping", help="joint map file (JSON/YAML/TOML) or a built-in map name"),
    mirror: bool = typer.Option(False, "--mirror/--no-mirror", help="also write HumanML3D's mirrored 'M' copies"),
    fps_override: list[str] = typer.Option(
        [], "--fps-override", help="true frame rate where a header is wrong: FPS for all files, or GLOB=FPS"
    ),
    units: str | None = typer.Option(None, "--units", help="m, cm, mm, in, ft, cmu or metres per unit (default: measured)"),
    up: str | None = typer.Option(None, "--up", help="up axis: y, z, -z ... (default: measured)"),
    handedness: str = typer.Option("check", "--handedness", help="check (skip mirrored files), fix or ignore"),
    overlap: int = typer.Option(48, "--overlap", help="frames shared by consecutive clips of a long take"),
    min_frames: int = typer.Option(40, "--min-frames", help="shortest clip kept, in 20 fps frames"),
    joints_fps: float = typer.Option(20.0, "--joints-fps", help="frame rate of .npy joint inputs"),
    asf: Path | None = typer.Option(None, "--asf", help="ASF skeleton for .amc files without one beside them"),
    caption: str = typer.Option("a person moves.", "--caption", help="caption for files without a description"),
    workers: int = typer.Option(1, "--workers", help="processes converting files in parallel"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
) -> None:
    """Convert motion-capture files into a HumanML3D-style folder (features, texts, Mean/Std, splits)."""
    from ikmo.data.converter import ConvertConfig, convert
    from ikmo.errors import IkmoError

    try:
        cfg = ConvertConfig(
            mirror=mirror,
            fps_override=_parse_fps(fps_override),
            units=_units(units),
            up=up,
            handedness=handedness,  # type: ignore[arg-type]
            overlap=overlap,
            min_frames=min_frames,
            joints_fps=joints_fps,
            asf=str(asf) if asf else None,
            caption=caption,
        )
        report = convert(src, out, config=cfg, mapping=mapping, progress=not quiet, workers=workers)
    except IkmoError as e:
        _fail(e)
    _summary(report)


@data_app.command("prepare")
def prepare_cmd(
    source: Path | None = typer.Option(None, "--source", help="folder holding open/ and bandai2/ (default: ../shared/data)"),
    out: Path | None = typer.Option(None, "--out", help="output root (default: $IKMO_CACHE/data)"),
    corpus: list[str] = typer.Option(["open", "bandai2"], "--corpus", help="open, bandai2 (repeat for both)"),
    mirror: bool = typer.Option(True, "--mirror/--no-mirror", help="add HumanML3D's mirrored copies"),
    sample: int | None = typer.Option(None, "--sample", help="convert only this many files per corpus"),
    workers: int = typer.Option(1, "--workers", help="processes converting files in parallel"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bars"),
) -> None:
    """Unpack and convert the open corpus (and Bandai-Namco, CC BY-NC) into ready dataset folders."""
    from rich.console import Console

    from ikmo.data.corpora import prepare
    from ikmo.errors import IkmoError

    try:
        path = prepare(source, out, tuple(corpus), mirror=mirror, sample=sample, progress=not quiet, workers=workers)
    except (IkmoError, FileNotFoundError) as e:
        _fail(e)
    Console().print(f"ready: [bold]{path}[/]")


@data_app.command("info")
def info_cmd(root: Path = typer.Argument(..., help="a HumanML3D-style folder")) -> None:
    """Splits, items, skipped items and feature statistics of a dataset folder."""
    import warnings

    from rich.console import Console
    from rich.table import Table

    from ikmo.data import layout
    from ikmo.data.dataset import MotionDataset
    from ikmo.errors import IkmoError

    console = Console()
    try:
        layout.check_folder(root)
        table = Table(title=str(root))
        for col in ("split", "ids", "items", "skipped", "frames", "mean length (s)"):
            table.add_column(col)
        example = None
        for split in (*layout.SPLITS,):
            if not (Path(root) / f"{split}.txt").is_file():
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    ds = MotionDataset(root, split, warn=False)
                except IkmoError as e:
                    table.add_row(split, "-", "-", "-", "-", str(e)[:60])
                    continue
            n_ids = len(layout.read_split(Path(root) / f"{split}.txt"))
            lengths = ds.lengths
            table.add_row(split, str(n_ids), str(len(ds)), str(len(ds.skipped)), str(int(lengths.sum())), f"{lengths.mean() / ds.fps:.2f}")
            example = example or ds
        console.print(table)
        if example is not None:
            console.print(f"skeleton: {example.skeleton!r}; example caption: {example.captions(0)[0]!r}")
            for name, reason in example.skipped[:5]:
                console.print(f"  skipped {name}: {reason}")
    except IkmoError as e:
        _fail(e)


@data_app.command("captions")
def captions_cmd(
    root: Path = typer.Argument(..., help="a HumanML3D-style folder"),
    per_clip: int = typer.Option(3, "--per-clip", help="captions to write per clip"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
) -> None:
    """Write captions from each clip's motion (legs, trunk, arms over time) into texts_generated/."""
    from rich.console import Console

    from ikmo.data.motion_text import write_generated_captions
    from ikmo.errors import IkmoError

    try:
        written, skipped = write_generated_captions(root, per_clip=per_clip, progress=not quiet)
    except IkmoError as e:
        _fail(e)
    Console().print(f"wrote captions for [bold]{written}[/] clips into {Path(root) / 'texts_generated'}" + (f" ({skipped} skipped)" if skipped else ""))


@data_app.command("pack")
def pack_cmd(
    root: Path = typer.Argument(..., help="a HumanML3D-style folder"),
    out: Path = typer.Option(..., "-o", "--out", help="the pack file to write (.safetensors)"),
    split: str = typer.Option("train", "--split", help="which split to pack"),
    max_mib: float = typer.Option(30.0, "--max-mib", help="size cap in MiB (the GPU machine takes 64 MiB of files in all)"),
) -> None:
    """One file holding a split's features (float16) and caption embeddings: the GPU recipe's training set."""
    from rich.console import Console

    from ikmo.data.dataset import MotionDataset
    from ikmo.data.pack import write_pack
    from ikmo.errors import IkmoError
    from ikmo.text import load_text_encoder

    try:
        report = write_pack(MotionDataset(root, split, warn=False), out, load_text_encoder("minilm"), max_mib=max_mib)
    except IkmoError as e:
        _fail(e)
    Console().print(
        f"packed [bold]{report.path}[/]: {report.clips} of {report.clips_in_split} clips, {report.frames} of "
        f"{report.frames_in_split} frames ({report.frames / report.frames_in_split:.0%}), {report.captions} captions, "
        f"{report.bytes / 2**20:.1f} MiB"
    )


@data_app.command("plot")
def plot_cmd(
    src: Path = typer.Argument(..., help="a dataset folder, or one motion file (.bvh, .amc, .npy)"),
    ids: list[str] = typer.Argument(None, help="clip ids to draw (dataset folder; default: three test clips)"),
    out: Path = typer.Option(Path("."), "-o", "--out", help="folder for the PNGs"),
    mapping: str | None = typer.Option(None, "--mapping", help="joint map for a motion file"),
    seconds: float = typer.Option(10.0, "--seconds", help="how much of a motion file to draw"),
) -> None:
    """Draw poses over time as PNGs, to check a conversion by eye."""
    from rich.console import Console

    from ikmo.data import layout
    from ikmo.data.plot import plot_clip, plot_joints
    from ikmo.errors import IkmoError

    console = Console()
    out.mkdir(parents=True, exist_ok=True)
    try:
        if src.is_dir():
            chosen = list(ids or [])
            if not chosen:
                split = src / "test.txt" if (src / "test.txt").is_file() else src / "all.txt"
                chosen = layout.read_split(split)[:3]
            for cid in chosen:
                console.print(plot_clip(src, cid, out / f"{cid}.png"))
        else:
            from ikmo.data.converter import load_joints
            from ikmo.data.joint_maps import builtin_map, load_map

            jmap = None
            if mapping:
                jmap = load_map(mapping) if Path(mapping).suffix else builtin_map(mapping)
            r = load_joints(src, mapping=jmap)
            joints = r.joints[: int(seconds * r.fps) + 1]
            console.print(plot_joints(joints, out / f"{src.stem}.png", title=f"{src.name} ({r.map_name})", fps=r.fps))
    except IkmoError as e:
        _fail(e)


@data_app.command("maps")
def maps_cmd(show: str | None = typer.Option(None, "--show", help="print this map as JSON (a template for --mapping)")) -> None:
    """List the built-in joint maps (source rig → HumanML3D's 22 joints)."""
    import json

    from rich.console import Console
    from rich.table import Table

    from ikmo.data.joint_maps import BUILTIN_MAPS, builtin_map
    from ikmo.errors import IkmoError

    if show:
        try:
            m = builtin_map(show)
        except IkmoError as e:
            _fail(e)
        typer.echo(json.dumps(m.model_dump(exclude_defaults=True, exclude={"requires"}), indent=2))
        return
    table = Table(title="built-in joint maps")
    table.add_column("name")
    table.add_column("rig")
    for m in BUILTIN_MAPS:
        table.add_row(m.name, m.description)
    Console().print(table)


def register(app: typer.Typer) -> None:
    app.add_typer(data_app, name="data")
