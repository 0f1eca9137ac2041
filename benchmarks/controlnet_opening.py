"""Does a fresh Motion ControlNet open, and how fast? Short control-training runs from the
shipped base, one per variant, side by side in one run, with the loop's diagnostics on:
gradient norms per part (encoders' last layers, their other layers, the trainable copy, the
zero-initialised outputs) and the x0 pelvis error with and without the ControlNet.

    python -m benchmarks.controlnet_opening [--steps 300] [--batch-size 16] [--variants zero-frozen zero default]

A variant is dash-separated words: ``zero`` (encoders' last layers and zero_out both start at
zero, the shipped recipe) or ``default`` (encoders' last layers at PyTorch's init; zero_out
alone starts at zero); ``frozen``: the copy of the denoiser's encoder is not trained (how the
shipped model was trained, by mistake); ``lr10``: 10× the learning rate; ``pos``: the position
loss on the predicted x0 (``traj_loss`` and ``pose_loss`` 1.0, train/control_loss.py); ``vel``: the
Trajectory Encoder also reads the path's velocity (``traj_velocity``); ``root20``: the feature MSE
weights the root's dims 20× (``root_loss_weight``); ``hint``: a third encoder reads the controls
as the features they decide (``feature_hint``, ikmo/control_hints.py); ``skip``: that and a
zero-initialised head correcting the output directly (``output_skip``); ``gate``: the hints and
the output gate blending the output towards them (``output_gate``); ``hlr20``: the output
heads learn at 20× the rate (``head_lr_mult``).
"""

from __future__ import annotations

import argparse
import csv
import os
import tempfile
from pathlib import Path

from rich.console import Console
from rich.table import Table

from ikmo.paths import assets_dir, cache_dir
from ikmo.train import load_train_config, train

RECIPE = Path(__file__).resolve().parents[1] / "configs" / "default" / "control_dual.yaml"


def run(variant: str, args: argparse.Namespace, root: Path) -> list[dict[str, str]]:
    words = variant.split("-")
    init = words[0]
    cfg = load_train_config(
        RECIPE, task="control", base=str(assets_dir() / "default"), out=str(root / variant), data=args.data,
        steps=args.steps, batch_size=args.batch_size, log_every=args.log_every, save_every=args.steps, warmup=args.warmup,
        lr=0.0002 * (10 if "lr10" in words else 1), num_workers=0, diagnostics=True, bf16=args.bf16,
        traj_loss=1.0 if "pos" in words else 0.0, pose_loss=1.0 if "pos" in words else 0.0,
        root_loss_weight=20.0 if "root20" in words else 1.0, head_lr_mult=20.0 if "hlr20" in words else 1.0,
        control={"mode": "dual", "pose_rotation_deg": 15.0, "encoder_init": init, "train_copy": "frozen" not in words,
                 "traj_velocity": "vel" in words, "feature_hint": bool({"hint", "skip", "gate"} & set(words)),
                 "output_skip": "skip" in words, "output_gate": "gate" in words},
    )  # fmt: skip
    train(cfg, progress=True)
    with open(root / variant / "log.csv") as f:
        return list(csv.DictReader(f))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--log-every", type=int, default=25)
    ap.add_argument("--warmup", type=int, default=50)
    ap.add_argument("--variants", nargs="+", default=["zero-frozen", "zero", "default"])
    ap.add_argument("--bf16", action="store_true", help="bfloat16 autocast (fast only on CPUs with AVX512-BF16/AMX)")
    ap.add_argument("--data", default=str(cache_dir() / "data" / "open+bandai2"))
    ap.add_argument("--out", default=None, help="keep the runs here (default: a temporary folder)")
    args = ap.parse_args()
    os.environ.setdefault("IKMO_CACHE", str(cache_dir()))
    console = Console()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out or tmp)
        logs = {v: run(v, args, root) for v in args.variants}
    cols = ("step", "loss", "loss_traj", "loss_pose", "grad_encoder_out", "grad_encoder", "grad_copy", "grad_zero_out", "w_zero_out",
            "pelvis_ratio_t900", "pelvis_ratio_t500", "pelvis_ratio_t100", "pelvis_err_t500")
    for variant, rows in logs.items():
        table = Table(title=f"{variant}: {args.steps} steps at batch {args.batch_size}")
        for c in cols:
            table.add_column(c, justify="right")
        for r in rows:
            table.add_row(*(f"{float(r[c]):.4g}" if r.get(c) not in (None, "") else "–" for c in cols))
        console.print(table)


if __name__ == "__main__":
    main()
