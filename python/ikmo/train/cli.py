"""``ikmo train base|control``: train from a YAML/TOML config and/or flags."""

from __future__ import annotations

from pathlib import Path

import typer

train_app = typer.Typer(help="Train the base model (text → motion) or the Motion ControlNet.", no_args_is_help=True)

_CONFIG = typer.Option(None, "--config", "-c", help="YAML/TOML/JSON file with TrainConfig fields.")
_BUDGET = typer.Option(None, "--budget", help="Wall-clock budget (2h, 90m, 1h30m): stop resumably once it is spent.")


def _run(task: str, config: Path | None, **flags) -> None:
    from rich.console import Console

    from ikmo.train import load_train_config, train
    from ikmo.train.config import parse_duration

    budget = flags.pop("budget", None)
    cfg = load_train_config(config, task=task, budget=parse_duration(budget) if budget else None, **flags)
    result = train(cfg)
    if result.stopped_at is not None:
        Console().print(f"[bold yellow]stopped[/] (budget or stop_at) after step {result.stopped_at} of {result.steps} "
                        f"(last loss {result.last_loss:.4f}); run the same command again to resume from {cfg.out}")
        return
    Console().print(f"[bold green]done[/]: {result.steps} steps, last loss {result.last_loss:.4f}; weights in {result.final}")


@train_app.command("base")
def base(
    data: Path = typer.Option(None, "--data", help="HumanML3D-style dataset folder."),
    out: Path = typer.Option(None, "--out", "-o", help="Run folder (checkpoints, log, plots); re-running resumes."),
    config: Path | None = _CONFIG,
    preset: str = typer.Option(None, help="Model size preset: cpu, paper or tiny."),
    steps: int = typer.Option(None),
    batch_size: int = typer.Option(None, "--batch-size"),
    lr: float = typer.Option(None),
    seed: int = typer.Option(None),
    num_workers: int = typer.Option(None, "--num-workers"),
    save_every: int = typer.Option(None, "--save-every"),
    bf16: bool = typer.Option(None, "--bf16/--no-bf16", help="CPU bfloat16 autocast."),
    device: str = typer.Option(None),
    budget: str = _BUDGET,
) -> None:
    """Train the text-to-motion denoiser."""
    _run("base", config, data=_s(data), out=_s(out), preset=preset, steps=steps, batch_size=batch_size, lr=lr,
         seed=seed, num_workers=num_workers, save_every=save_every, bf16=bf16, device=device, budget=budget)


@train_app.command("control")
def control(
    data: Path = typer.Option(None, "--data", help="HumanML3D-style dataset folder."),
    base: Path = typer.Option(None, "--base", help="Trained base checkpoint folder."),
    out: Path = typer.Option(None, "--out", "-o", help="Run folder; re-running resumes."),
    config: Path | None = _CONFIG,
    mode: str = typer.Option(None, help="dual (IKMo) or single (OmniControl-style baseline)."),
    rotation: float = typer.Option(None, help="Max random pose rotation in degrees (0: off)."),
    steps: int = typer.Option(None),
    batch_size: int = typer.Option(None, "--batch-size"),
    lr: float = typer.Option(None),
    seed: int = typer.Option(None),
    num_workers: int = typer.Option(None, "--num-workers"),
    save_every: int = typer.Option(None, "--save-every"),
    bf16: bool = typer.Option(None, "--bf16/--no-bf16"),
    device: str = typer.Option(None),
    budget: str = _BUDGET,
    diagnostics: bool = typer.Option(None, "--diagnostics/--no-diagnostics", help="Log gradient norms per part and the probe's pelvis ratios."),
    log_every: int = typer.Option(None, "--log-every"),
    traj_loss: float = typer.Option(None, "--traj-loss", help="Weight of the pelvis position loss at trajectory frames (m²)."),
    pose_loss: float = typer.Option(None, "--pose-loss", help="Weight of the root-relative joint loss at keyframes (m²)."),
) -> None:
    """Train the Motion ControlNet and its encoders on a frozen base model."""
    control_cfg = {}
    if mode is not None:
        control_cfg["mode"] = mode
    if rotation is not None:
        control_cfg["pose_rotation_deg"] = rotation
    _run("control", config, data=_s(data), base=_s(base), out=_s(out), control=control_cfg or None, steps=steps,
         batch_size=batch_size, lr=lr, seed=seed, num_workers=num_workers, save_every=save_every, bf16=bf16, device=device,
         budget=budget, diagnostics=diagnostics, log_every=log_every, traj_loss=traj_loss, pose_loss=pose_loss)


@train_app.command("assemble")
def assemble_cmd(
    main: Path = typer.Argument(..., help="The trained IKMo checkpoint (dual ControlNet on its base)."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder to write (e.g. python/ikmo/assets/default)."),
    variant: list[str] = typer.Option([], "--variant", help="NAME=CHECKPOINT trained on the same base; repeatable."),
    card: Path = typer.Option(None, "--card", help="Model card (Markdown) to include."),
    full_precision: bool = typer.Option(False, "--fp32", help="Keep float32 weights (default: float16)."),
    keep_variants: bool = typer.Option(
        False, "--keep-variants", help="Carry over the variants already in --out that --variant does not name."
    ),
) -> None:
    """Package a trained model and its ablation variants into one checkpoint folder."""
    from rich.console import Console

    from ikmo.errors import IkmoError, print_error
    from ikmo.model.checkpoint import Checkpoint
    from ikmo.train.assemble import assemble, folder_size

    pairs = {}
    for item in variant:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise typer.BadParameter(f"--variant {item!r}: expected NAME=CHECKPOINT")
        pairs[name] = path
    try:
        folder = assemble(main, out, pairs, half=not full_precision, card=card, keep_variants=keep_variants)
    except (IkmoError, FileNotFoundError) as e:
        print_error(e)
        raise typer.Exit(2) from None
    names = Checkpoint.variants(folder)
    Console().print(f"wrote {folder} ({folder_size(folder) / 1e6:.1f} MB; variants: {', '.join(names) or 'none'})")


def _s(p: Path | None) -> str | None:
    return None if p is None else str(p)


def register(app: typer.Typer) -> None:
    app.add_typer(train_app, name="train")
