"""``ikmo eval`` (the paper's tables for a checkpoint) and ``ikmo train evaluator``."""

from __future__ import annotations

import shlex
from dataclasses import replace
from pathlib import Path

import typer


def _fail(e: Exception) -> None:
    from ikmo.errors import print_error

    print_error(e)
    raise typer.Exit(2)


def eval_cmd(
    ctx: typer.Context,
    data: Path | None = typer.Option(None, "--data", help="HumanML3D-style folder (default: the data the model was trained on)."),
    model: Path | None = typer.Option(None, "--model", help="Checkpoint folder (default: the shipped default model)."),
    ablation: list[str] = typer.Option(
        [], "--ablation", help="none, no-optimization, no-controlnet, no-foot-plant or single-mechanism; repeat for several (default: all)."
    ),
    rotations: bool = typer.Option(False, "--rotations/--no-rotations", help="Add the rotation study (rotated eval poses; the no-rotation variant)."),
    replications: int | None = typer.Option(None, "--replications", help="Repeat with new seeds; tables show mean ± 95 % interval."),
    limit: int | None = typer.Option(None, "--limit", help="Evaluate the first N test motions (a quick check; every file is still written)."),
    motions: int | None = typer.Option(None, "--motions", help="Test motions per level, spread over the split (0: all)."),
    protocol: str = typer.Option("cpu", "--protocol", help="cpu (fits 30 minutes on 2 cores) or paper (the field's full protocol)."),
    steps: int | None = typer.Option(None, "--steps", help="Sampling steps (overrides the protocol)."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Folder for results.json/csv/md and the plots (default: eval-results/<model>)."),
    evaluator: Path | None = typer.Option(None, "--evaluator", help="Evaluator folder from `ikmo train evaluator` (default: found by dataset)."),
    t2m_evaluator: Path | None = typer.Option(None, "--t2m-evaluator", help="The original T2M evaluator: finest.tar or its checkpoints/<dataset> folder."),
    glove: Path | None = typer.Option(None, "--glove", help="Folder with the GloVe files (our_vab_data.npy, our_vab_words.pkl, our_vab_idx.pkl)."),
    t2m_stats: Path | None = typer.Option(None, "--t2m-stats", help="Folder with t2m_mean.npy/t2m_std.npy (kit_* for KIT) for --t2m-evaluator."),
    seed: int | None = typer.Option(None, "--seed"),
    device: str = typer.Option("cpu", "--device", help="Where the model runs (cpu, cuda)."),
    threads: int | None = typer.Option(None, "--threads", help="torch threads (1 is faster while another job uses the cores)."),
    table: str | None = typer.Option(None, "--table", help="paper: assemble the paper's Tables 1, 3, 4, 5 from results files and stop."),
    results: list[Path] = typer.Option([], "--results", help="results.json files or folders for --table (repeat; default: --out)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Evaluate a checkpoint on a test split: FID, R-precision, diversity, multimodality, foot skating,
    control errors and Pose Dist at every sparsity level, for the model and its ablations."""
    from rich.console import Console

    from ikmo.errors import IkmoError

    console = Console()
    default_out = Path("eval-results") / (model.name if model is not None else "default")
    try:
        if table is not None:
            _tables(table, results or [out or default_out], out, console)
            return
        import torch

        from ikmo.eval.evaluator import load_t2m
        from ikmo.eval.protocol import PROTOCOLS, select_methods

        if threads:
            torch.set_num_threads(threads)
        from ikmo.eval.report import write_results
        from ikmo.eval.runner import evaluate

        if protocol not in PROTOCOLS:
            raise typer.BadParameter(f"--protocol: expected one of {', '.join(PROTOCOLS)}, got {protocol!r}")
        proto = PROTOCOLS[protocol].with_overrides(replications=replications, steps=steps, seed=seed)
        if motions is not None:
            proto = replace(proto, motions=motions if motions > 0 else None)
        if limit is not None:
            proto = proto.with_overrides(motions=limit, first=True)
        methods = select_methods(ablation, rotations)
        ev = load_t2m(t2m_evaluator, glove_dir=glove, stats_dir=t2m_stats) if t2m_evaluator is not None else None
        res = evaluate(model, data, methods, proto, ev, evaluator_path=evaluator, glove_dir=glove, device=device,
                       progress=not quiet, log=lambda m: console.print(f"[yellow]{m}[/]", highlight=False))
        res["command"] = _command_line(ctx)
        folder = out or default_out
        paths = write_results(res, folder)
    except (IkmoError, ValueError) as e:
        _fail(e)
    from ikmo.eval.tables import paper_tables

    console.print(paper_tables([res]), markup=False, highlight=False)
    console.print(f"[bold green]done[/] in {res['timing']['total_seconds']:.0f} s: " + ", ".join(str(p) for p in paths.values()))


def _command_line(ctx: typer.Context) -> str:
    """The command as typed (the options given on the command line, in a canonical form)."""
    words = ["ikmo", ctx.info_name or "eval"]
    for param in ctx.command.params:
        name = param.name or ""
        source = ctx.get_parameter_source(name)
        if source is None or source.name != "COMMANDLINE":
            continue
        value = ctx.params[name]
        flag = param.opts[0] if param.opts else name
        if getattr(param, "is_flag", False):
            words.append(flag if value else (param.secondary_opts or [flag])[0])
        elif isinstance(value, (list, tuple)):
            for v in value:
                words += [flag, str(v)]
        else:
            words += [flag, str(value)]
    return shlex.join(words)


def _tables(kind: str, sources: list[Path], out: Path | None, console) -> None:
    from ikmo.eval.tables import load_results, paper_tables
    from ikmo.utils.atomic import write_text_atomic

    if kind != "paper":
        raise ValueError(f"--table: expected 'paper', got {kind!r}")
    loaded = [load_results(p) for p in sources]
    text = paper_tables(loaded)
    target_dir = out or Path(loaded[0]["_path"]).parent
    target = target_dir / "paper_tables.md"
    write_text_atomic(target, "# ikmo — the paper's tables\n\n" + text)
    console.print(text, markup=False, highlight=False)
    console.print(f"[bold green]written[/] {target}")


def train_evaluator_cmd(
    data: Path = typer.Option(..., "--data", help="HumanML3D-style dataset folder."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Evaluator folder (default: the cache, where ikmo eval finds it)."),
    preset: str = typer.Option("cpu", "--preset", help="cpu, t2m (the original sizes) or tiny."),
    glove: Path | None = typer.Option(None, "--glove", help="Use the original GloVe word vectors from this folder instead of our text encoder."),
    decomp_steps: int | None = typer.Option(None, "--movement-steps", help="Steps of stage 1 (movement autoencoder)."),
    steps: int | None = typer.Option(None, "--steps", help="Steps of stage 2 (contrastive text-motion)."),
    batch_size: int | None = typer.Option(None, "--batch-size"),
    lr: float | None = typer.Option(None, "--lr"),
    seed: int | None = typer.Option(None, "--seed"),
    threads: int | None = typer.Option(None, "--threads"),
    quiet: bool = typer.Option(False, "--quiet"),
) -> None:
    """Train the text-to-motion evaluator (movement encoder, motion and text GRUs) on a dataset."""
    from rich.console import Console

    from ikmo.errors import IkmoError
    from ikmo.eval.train import EvaluatorTrainConfig, train_evaluator

    console = Console()
    try:
        cfg = EvaluatorTrainConfig(data=str(data)).with_overrides(
            out=str(out) if out else None, preset=preset, words="glove" if glove else None, glove=str(glove) if glove else None,
            decomp_steps=decomp_steps, match_steps=steps, batch_size=batch_size, lr=lr, seed=seed, threads=threads,
        )
        res = train_evaluator(cfg, progress=not quiet, log=lambda m: None)
    except (IkmoError, ValueError) as e:
        _fail(e)
    console.print(f"[bold green]done[/] in {res.seconds:.0f} s: evaluator in {res.out} (validation R-precision top-3 "
                  f"{res.val_r_precision_top3:.3f})")


def register(app: typer.Typer) -> None:
    from ikmo.train.cli import train_app

    train_app.command("evaluator")(train_evaluator_cmd)
    app.command("eval")(eval_cmd)
