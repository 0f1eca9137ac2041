"""``ikmo eval`` (the paper's tables for a checkpoint) and ``ikmo train evaluator``."""

from __future__ import annotations

import shlex
from pathlib import Path

import typer

from ikmo.schedules import schedule_help


def _fail(e: Exception) -> None:
    from ikmo.errors import print_error

    print_error(e)
    raise typer.Exit(2)


def eval_cmd(
    ctx: typer.Context,
    data: Path | None = typer.Option(None, "--data", help="HumanML3D-style folder (default: the data the model was trained on)."),
    model: Path | None = typer.Option(None, "--model", help="Checkpoint folder (default: the shipped default model)."),
    ablation: list[str] = typer.Option(
        [], "--ablation", help="none, no-optimization, no-controlnet, no-foot-plant or single-mechanism; repeat for several "
        "(default: ours, no-optimization, no-controlnet, single-mechanism)."
    ),
    rotations: bool = typer.Option(False, "--rotations/--no-rotations", help="Add the rotation study (rotated eval poses; the no-rotation variant)."),
    protocol: str = typer.Option("default", "--protocol", help="default (≤ 60 min on 2 cores), quick (≤ 5 min), full (every test motion) or paper."),
    quick: bool = typer.Option(False, "--quick", help="The quick protocol (a development check)."),
    full: bool = typer.Option(False, "--full", help="The full protocol: every test motion; rerun the same command to resume."),
    seeds: int | None = typer.Option(None, "--seeds", help="Paired seeds (windows, control frames and noise drawn anew per seed)."),
    limit: int | None = typer.Option(None, "--limit", help="Evaluate the first N test motions (a quick check; every file is still written)."),
    motions: int | None = typer.Option(None, "--motions", help="Test motions per level, stratified by source, one per take (0: all)."),
    schedule: str | None = typer.Option(None, "--schedule", help=f"A named schedule's steps and Motion Optimization ({schedule_help()}; default: the protocol's, ikmo generate's)."),
    steps: int | None = typer.Option(None, "--steps", help="Sampling steps (overrides the protocol and --schedule)."),
    guidance: list[str] = typer.Option([], "--guidance", help="Motion Optimization setting KEY=VALUE over the protocol's (repeatable: final_iters=1000, early_iters=2, ...); a method's own settings still win."),
    smoothing: float | None = typer.Option(None, "--smoothing", min=0.0, max=1e4, help="Finishing's jitter removal and legs' smoothing, λ (default: ikmo generate's; 0: off)."),
    level: list[str] = typer.Option([], "--level", help="Sparsity levels to run instead of the protocol's (repeatable: 1, 2, 5, every10, 25%, 100%, ...)."),
    source: list[str] = typer.Option([], "--source", help="Keep only the test motions of this source (repeatable; bandai2, cmu, ...)."),
    exclude_source: list[str] = typer.Option([], "--exclude-source", help="Leave out the test motions of this source (repeatable): a held-out-source check."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Folder for results.json/csv/md, the plots and the kept shards (default: eval-results/<model>)."),
    fresh: bool = typer.Option(False, "--fresh", help="Discard kept shards of an earlier run with the same settings."),
    evaluator: Path | None = typer.Option(None, "--evaluator", help="Evaluator folder from `ikmo train evaluator` (default: found by dataset)."),
    t2m_evaluator: Path | None = typer.Option(None, "--t2m-evaluator", help="The original T2M evaluator: finest.tar or its checkpoints/<dataset> folder."),
    glove: Path | None = typer.Option(None, "--glove", help="Folder with the GloVe files (our_vab_data.npy, our_vab_words.pkl, our_vab_idx.pkl)."),
    t2m_stats: Path | None = typer.Option(None, "--t2m-stats", help="Folder with t2m_mean.npy/t2m_std.npy (kit_* for KIT) for --t2m-evaluator."),
    seed: int | None = typer.Option(None, "--seed"),
    device: str = typer.Option("cpu", "--device", help="Where the model runs (cpu, cuda; under torchrun each rank takes its own GPU)."),
    threads: int | None = typer.Option(None, "--threads", help="torch threads (1 is faster while another job uses the cores)."),
    table: str | None = typer.Option(None, "--table", help="paper: assemble the paper's Tables 1, 3, 4, 5 from results files and stop."),
    results: list[Path] = typer.Option([], "--results", help="results.json files or folders for --table (repeat; default: --out)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Evaluate a checkpoint on a test split: FID, KID, R-precision, diversity, control errors,
    realism and in-betweening for the model and its ablations, with paired intervals and the
    noise margins; `ikmo eval margins` and `ikmo eval compare` are its subcommands."""
    if ctx.invoked_subcommand is not None:
        return
    from rich.console import Console

    from ikmo.errors import IkmoError

    console = Console()
    default_out = Path("eval-results") / (model.name if model is not None else "default")
    try:
        if table is not None:
            _tables(table, results or [out or default_out], out, console)
            return
        import torch

        from ikmo.eval.distributed import from_environment
        from ikmo.eval.evaluator import load_t2m
        from ikmo.eval.protocol import select_methods

        if threads:
            torch.set_num_threads(threads)
        from ikmo.eval.report import write_results
        from ikmo.eval.runner import evaluate

        proto = _protocol(protocol, quick, full, schedule, seeds=seeds, steps=steps, seed=seed, motions=motions, limit=limit,
                          smoothing=smoothing, guidance=tuple(guidance), levels=tuple(level) or None, sources=tuple(source) or None, exclude_sources=tuple(exclude_source) or None)
        methods = select_methods(ablation, rotations)
        ranks, device = from_environment(device)
        ev = load_t2m(t2m_evaluator, glove_dir=glove, stats_dir=t2m_stats) if t2m_evaluator is not None else None
        folder = out or default_out
        if fresh and ranks.is_main:
            import shutil

            shutil.rmtree(folder / "shards", ignore_errors=True)
        log = (lambda m: console.print(f"[yellow]{m}[/]", highlight=False)) if ranks.is_main else (lambda m: None)
        res = evaluate(model, data, methods, proto, ev, evaluator_path=evaluator, glove_dir=glove, device=device,
                       progress=not quiet, log=log, work_dir=folder / "shards", ranks=ranks)
        if res is None:  # another rank writes the results
            return
        res["command"] = _command_line(ctx)
        paths = write_results(res, folder)
    except (IkmoError, ValueError) as e:
        _fail(e)
    from ikmo.eval.report import summary_text

    console.print(summary_text(res), markup=False, highlight=False)
    timing = res["timing"]
    secs = timing["total_seconds"]
    again = ""
    if timing.get("resumed_shards"):
        again = f"; with the {timing['resumed_shards']} reused shard(s) an uninterrupted run takes {timing['uninterrupted_seconds'] / 60:.1f} min"
    console.print(f"[bold green]done[/] in {secs:.0f} s ({secs / 60:.1f} min{again}): " + ", ".join(str(p) for p in paths.values()))


def _protocol(name: str, quick: bool, full: bool, schedule: str | None = None, **overrides):
    from dataclasses import replace

    from ikmo.eval.protocol import PROTOCOLS
    from ikmo.schedules import get_schedule

    if quick and full:
        raise typer.BadParameter("--quick and --full: choose one")
    name = "quick" if quick else "full" if full else name
    if name not in PROTOCOLS:
        raise typer.BadParameter(f"--protocol: expected one of {', '.join(PROTOCOLS)}, got {name!r}")
    motions, limit, levels = overrides.pop("motions"), overrides.pop("limit"), overrides.pop("levels", None)
    guidance = overrides.pop("guidance", ())
    proto = PROTOCOLS[name]
    if levels:  # multimodality moves to the first level when its own is not run
        proto = replace(proto, levels=levels, mm_level=proto.mm_level if proto.mm_level in levels else levels[0])
    if schedule is not None:
        plan = get_schedule(schedule)
        proto = replace(proto, steps=plan.steps, guidance=dict(plan.guidance), cfg_min_t=plan.cfg_min_t)
    if guidance:
        from ikmo.diffusion.guidance import parse_overrides

        proto = replace(proto, guidance={**proto.guidance, **parse_overrides(guidance)})
    proto = proto.with_overrides(**overrides)
    if motions is not None:
        proto = replace(proto, motions=motions if motions > 0 else None)
    if limit is not None:
        proto = proto.with_overrides(motions=limit, first=True)
    return proto


def margins_cmd(
    results_dir: Path | None = typer.Option(None, "--results", help="A default run's folder: its seed-to-seed spread joins the margins."),
    data: Path | None = typer.Option(None, "--data", help="HumanML3D-style folder (default: the prepared corpus)."),
    evaluator: Path | None = typer.Option(None, "--evaluator", help="Evaluator folder (default: found by dataset)."),
    splits: int = typer.Option(200, "--splits", help="Random take-disjoint cuts of the test split."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Where to write (default: the committed python/ikmo/eval/margins.json)."),
    only: list[str] = typer.Option([], "--only", help="Measure these metrics and merge them into the existing file (--out), keeping every other margin; repeatable."),
    quiet: bool = typer.Option(False, "--quiet"),
) -> None:
    """Measure the default protocol's noise floor (real vs real halves, seed-to-seed spread) and
    write the margins file that the report judges differences against. With --only, a metric
    added since the file was made gets its margin and the others stay as they are."""
    import json

    from rich.console import Console

    from ikmo.errors import IkmoError
    from ikmo.eval import margins as mg
    from ikmo.eval import stats
    from ikmo.eval.evaluator import dataset_fingerprint, find_evaluator
    from ikmo.eval.protocol import PROTOCOLS
    from ikmo.eval.runner import reference_embeddings
    from ikmo.eval.tables import load_results
    from ikmo.paths import cache_dir

    console = Console()
    try:
        res = load_results(results_dir) if results_dir is not None else None
        folder = Path(data) if data is not None else Path(res["data"]["root"]) if res and res["data"].get("root") else cache_dir() / "data" / "open+bandai2"
        ev = find_evaluator(folder, evaluator)
        proto = PROTOCOLS["default"]
        if res is not None and res["evaluator"]["identity"] != ev.identity:
            raise ValueError(f"{results_dir}: that run used evaluator {res['evaluator']['identity']}, this is {ev.identity}")
        emb, _ = reference_embeddings(ev, folder, dataset_fingerprint(folder), proto.seed + 7777, not quiet)
        doc = mg.build(ev, folder, proto, splits, res, stats.Reference(emb), progress=not quiet)
        target = out or mg.MARGINS_FILE
        if only:
            if not target.is_file():
                raise ValueError(f"--only: {target} does not exist; measure every metric first (without --only)")
            doc = mg.merged(json.loads(target.read_text(encoding="utf-8")), doc, only)
        path = mg.write(doc, target)
        if res is not None and results_dir is not None:  # the run's report now uses these margins
            from ikmo.eval.report import rejudge, write_results

            write_results(rejudge(res, {**doc, "_path": str(path)}), Path(res["_path"]).parent)
    except (IkmoError, ValueError, OSError) as e:
        _fail(e)
    for name, m in doc["metrics"].items():
        console.print(f"{name:24s} {m['margin']:.5g}  ({m['from']})", highlight=False)
    rvr = doc["real_vs_real"]
    console.print(f"real vs real (two halves of {doc['motions_per_half']}): FID {rvr['fid']['mean']:.3f}, KID {rvr['kid']['mean']:.4f}")
    console.print(f"[bold green]written[/] {path}")


def compare_cmd(
    a: Path = typer.Argument(..., help="Results folder A (from `ikmo eval`)."),
    b: Path = typer.Argument(..., help="Results folder B: the same protocol, motions and seeds."),
    row: str = typer.Option("ours", "--row", help="Which row of each run to compare (ours, no-controlnet, ours@raw, ...)."),
    row_b: str | None = typer.Option(None, "--row-b", help="B's row, where it differs (two rows of one run: --row ours+rot --row-b no-rotation+rot)."),
) -> None:
    """Paired comparison of one row of two runs (two checkpoints, or two builds): per-metric
    difference, 95 % bootstrap interval, Holm-adjusted p and the margin verdict."""
    from rich.console import Console

    from ikmo.errors import IkmoError
    from ikmo.eval.compare import compare_runs, render

    try:
        found = compare_runs(a, b, row, row_b=row_b)
    except (IkmoError, ValueError) as e:
        _fail(e)
    Console().print(render(found, a, b, row, row_b), markup=False, highlight=False)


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


def cross_joint_cmd(
    model: Path | None = typer.Option(None, "--model", help="Checkpoint folder (default: the shipped default model)."),
    data: Path | None = typer.Option(None, "--data", help="HumanML3D-style folder (default: the data the model was trained on)."),
    motions: int = typer.Option(32, "--motions", help="Test motions, stratified by source, one per take."),
    setting: list[str] = typer.Option([], "--setting", help="pelvis, left_foot, right_foot, head, left_wrist, right_wrist or "
                                      "random_pair; repeat for several (default: all seven)."),
    steps: int = typer.Option(10, "--steps", help="Sampling steps."),
    out: Path = typer.Option(Path("eval-results") / "cross-joint", "--out", "-o", help="Folder for cross_joint.json/md and the kept shards."),
    evaluator: Path | None = typer.Option(None, "--evaluator", help="Evaluator folder (default: found by dataset)."),
    seed: int = typer.Option(0, "--seed"),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """OmniControl's cross-joint protocol: one joint (or a random pair) on a path from a real
    test motion at five sparsity levels; Traj.err / Loc.err / Avg.err and realism with intervals.
    Rerun the same command to resume."""
    import json

    from rich.console import Console

    from ikmo.errors import IkmoError
    from ikmo.eval.cross_joint import SETTINGS, CrossJointProtocol, evaluate_cross_joint, markdown
    from ikmo.utils.atomic import write_text_atomic

    console = Console()
    try:
        proto = CrossJointProtocol(motions=motions, settings=tuple(setting) or SETTINGS, steps=steps, seed=seed)
        res = evaluate_cross_joint(model, data, proto, work_dir=out / "shards", progress=not quiet, evaluator_path=evaluator)
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out / "cross_joint.json", json.dumps(res, indent=1, default=str))
        write_text_atomic(out / "cross_joint.md", markdown(res))
    except (IkmoError, ValueError) as e:
        _fail(e)
    console.print(markdown(res), markup=False, highlight=False)
    console.print(f"[bold green]written[/] {out / 'cross_joint.md'}")


def register(app: typer.Typer) -> None:
    from ikmo.train.cli import train_app

    train_app.command("evaluator")(train_evaluator_cmd)
    eval_app = typer.Typer(invoke_without_command=True, add_completion=False, pretty_exceptions_enable=False)
    eval_app.callback()(eval_cmd)
    eval_app.command("margins")(margins_cmd)
    eval_app.command("compare")(compare_cmd)
    eval_app.command("cross-joint")(cross_joint_cmd)
    app.add_typer(eval_app, name="eval")
