"""The GPU recipe (``scripts/train_gpu.sh``): a budgeted training run that fits the lent device.

The device gets the working tree (tracked and untracked-not-ignored files plus carried paths,
64 MiB in all; ``../shared`` does not travel), runs Python with torch but no Rust toolchain,
gives about 15 minutes of device time per task, and brings back at most 8 files of at most
16 MiB each from ``$OUT``, no more than two folders down. So the run reads an ``ikmo data pack``
file (features and caption embeddings, no text encoder needed), takes the torch-only path,
stops on a wall-clock budget, and copies float16 weights to ``$OUT`` each time it saves.

``--dry-run`` (here, on the CPU, in CI) checks those limits on this checkout and runs a few
steps on the torch-only path with the same outputs, in a temporary ``$OUT``.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

MIB = 1024 * 1024
TREE_LIMIT = 64 * MIB
PACK_LIMIT = 30 * MIB
FILE_LIMIT = 16 * MIB
MAX_FILES = 8
MAX_DEPTH = 2  # $OUT/a/b/file comes back, $OUT/a/b/c/file does not
NAME = re.compile(r"^[A-Za-z0-9._-]+$")
REPO = Path(__file__).resolve().parents[3]
RECIPE = REPO / "configs" / "gpu" / "control.yaml"
DEFAULT_PACK = REPO / ".gpu" / "pack.safetensors"


@dataclass
class LimitReport:
    """What was checked, for the dry run's summary; ``problems`` empty = within every limit."""

    lines: list[str]
    problems: list[str]


def tree_bytes(repo: Path, carried: list[Path]) -> int:
    """Bytes that would travel: tracked and untracked-not-ignored files, plus carried paths."""
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=repo, capture_output=True, check=True
    ).stdout.split(b"\0")
    total = sum((repo / os.fsdecode(p)).stat().st_size for p in listed if p and (repo / os.fsdecode(p)).is_file())
    for c in carried:
        files = [c] if c.is_file() else [f for f in c.rglob("*") if f.is_file()]
        total += sum(f.stat().st_size for f in files)
    return total


def check_outputs(out: Path) -> list[str]:
    """Problems with what ``out`` would bring back (count, size, names, depth)."""
    problems = []
    files = [f for f in out.rglob("*") if f.is_file()]
    if len(files) > MAX_FILES:
        problems.append(f"$OUT holds {len(files)} files, at most {MAX_FILES} come back")
    for f in files:
        rel = f.relative_to(out)
        if f.stat().st_size > FILE_LIMIT:
            problems.append(f"$OUT/{rel}: {f.stat().st_size / MIB:.1f} MiB, at most {FILE_LIMIT // MIB} MiB per file come back")
        if len(rel.parts) > MAX_DEPTH + 1:
            problems.append(f"$OUT/{rel}: more than {MAX_DEPTH} folders down does not come back")
        if not all(NAME.match(p) for p in rel.parts):
            problems.append(f"$OUT/{rel}: only letters, digits, '.', '_' and '-' come back")
    return problems


def check_inputs(pack: Path, repo: Path) -> LimitReport:
    lines, problems = [], []
    if not pack.is_file():
        problems.append(f"{pack}: no pack (make it with `ikmo data pack DATA -o {pack}`)")
    else:
        size = pack.stat().st_size
        lines.append(f"pack {pack}: {size / MIB:.1f} MiB (limit {PACK_LIMIT // MIB})")
        if size > PACK_LIMIT:
            problems.append(f"{pack}: {size / MIB:.1f} MiB, over the pack's {PACK_LIMIT // MIB} MiB")
    carried = [pack] if pack.is_file() and _ignored(pack, repo) else []
    total = tree_bytes(repo, carried)
    lines.append(f"working tree that travels (carried pack included): {total / MIB:.1f} MiB (limit {TREE_LIMIT // MIB})")
    if total > TREE_LIMIT:
        problems.append(f"the working tree that travels is {total / MIB:.1f} MiB, over {TREE_LIMIT // MIB} MiB")
    return LimitReport(lines, problems)


def _ignored(path: Path, repo: Path) -> bool:
    try:
        rel = path.resolve().relative_to(repo)
    except ValueError:
        return True  # outside the checkout: it would have to be copied in and carried
    return subprocess.run(["git", "check-ignore", "-q", str(rel)], cwd=repo).returncode == 0


def export_weights(out: Path):  # type: ignore[no-untyped-def]
    """``on_save``: the checkpoint's weights as float16 into ``out/weights`` (2 files)."""
    from ikmo.model.checkpoint import Checkpoint

    def save(step: int, folder: Path) -> None:
        Checkpoint.load(folder).save(out / "weights", half=True)
        (out / "weights" / "STEP").write_text(f"{step}\n")

    return save


def run(args: argparse.Namespace) -> int:
    from ikmo.train import load_train_config, train

    out = Path(args.out or os.environ.get("OUT") or "runs/gpu-out")
    out.mkdir(parents=True, exist_ok=True)
    run_dir = Path(args.run_dir or tempfile.mkdtemp(prefix="ikmo-gpu-run-"))
    overrides = dict(data=str(args.pack), base=str(args.base), out=str(run_dir), budget=args.minutes * 60.0)
    if args.dry_run:
        overrides |= dict(steps=args.dry_steps, batch_size=4, num_workers=0, save_every=max(1, args.dry_steps // 2),
                          log_every=1, warmup=1, device="cpu", bf16=False)  # fmt: skip
    cfg = load_train_config(args.config, task="control", **overrides)
    result = train(cfg, progress=not args.quiet, on_save=export_weights(out))
    for name in ("log.csv", "loss.png"):
        if (run_dir / name).is_file():
            shutil.copy2(run_dir / name, out / name)
    print(f"trained to step {result.stopped_at or result.steps} of {result.steps}; weights in {out / 'weights'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="scripts/train_gpu.sh", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dry-run", action="store_true", help="check the device's limits and run a few CPU steps (torch only)")
    ap.add_argument("--pack", type=Path, default=DEFAULT_PACK, help="the training set (`ikmo data pack`)")
    ap.add_argument("--base", type=Path, default=REPO / "python" / "ikmo" / "assets" / "default", help="the base checkpoint")
    ap.add_argument("--config", type=Path, default=RECIPE, help="the training recipe")
    ap.add_argument("--minutes", type=float, default=8.0, help="training budget (the device gives about 15 minutes in all)")
    ap.add_argument("--out", type=Path, default=None, help="where the files to bring back go (default $OUT)")
    ap.add_argument("--run-dir", type=Path, default=None, help="the run's own folder (checkpoints with optimizer state)")
    ap.add_argument("--dry-steps", type=int, default=4)
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    report = check_inputs(args.pack.resolve(), REPO)
    for line in report.lines:
        print(line)
    if report.problems:
        for p in report.problems:
            print(f"error: {p}", file=sys.stderr)
        return 2
    if not args.dry_run:
        return run(args)
    os.environ["IKMO_NO_RUST"] = "1"  # children too; this process checks below that it took effect
    from ikmo import kinematics

    if kinematics.backend() != "torch":
        print("error: the dry run must take the torch-only path: run it in a fresh process", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        args.out = args.out or Path(tmp) / "OUT"
        args.run_dir = Path(tmp) / "run"
        run(args)
        problems = check_outputs(args.out)
        files = sorted(f for f in args.out.rglob("*") if f.is_file())
        for f in files:
            print(f"$OUT/{f.relative_to(args.out)}: {f.stat().st_size / MIB:.2f} MiB")
    if problems:
        for p in problems:
            print(f"error: {p}", file=sys.stderr)
        return 2
    print("dry run: within the device's limits")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
