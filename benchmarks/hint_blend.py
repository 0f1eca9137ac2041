"""How the pelvis path responds to moving the model's root features towards the feature hints
(ikmo/control_hints.py): on the diagnostics probe (validation motions, fixed noise), the base's
x0 root features moved a share w of the way to the hint, all four together or some alone, and
the x0 pelvis error at the controlled frames. Why feature MSE alone does not open the
ControlNet, and why the output gate moves the root as a whole (docs/training.md).

    python -m benchmarks.hint_blend [--model python/ikmo/assets/default] [--levels 100% every10 25% 5] [--path spline]
"""

from __future__ import annotations

import argparse

import torch
from rich.console import Console
from rich.table import Table

from ikmo import kinematics
from ikmo.control import Controls, frames_for_level, level_stride
from ikmo.control_hints import feature_hints
from ikmo.diffusion import NoiseSchedule
from ikmo.model import ControlConfig
from ikmo.model.checkpoint import Checkpoint
from ikmo.paths import assets_dir, cache_dir
from ikmo.skeleton import resolve
from ikmo.text import load_text_encoder
from ikmo.train.diagnostics import ControlProbe

GROUPS = {"all four": (0, 1, 2, 3), "rotation alone": (0,), "velocities alone": (1, 2)}
SHARES = (0.0, 0.25, 0.5, 0.75, 1.0)


def level_mask(level: str, mask: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    out = torch.zeros_like(mask)
    for i in range(mask.shape[0]):
        n = int(mask[i].sum())
        stride = level_stride(level)
        if stride is not None:
            out[i, 0:n:stride] = True
        else:
            out[i, torch.randperm(n, generator=generator)[: frames_for_level(level, n)]] = True
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=str(assets_dir() / "default"))
    ap.add_argument("--data", default=str(cache_dir() / "data" / "open+bandai2"))
    ap.add_argument("--levels", nargs="+", default=["100%", "every10", "25%", "5"])
    ap.add_argument("--path", default="linear", choices=["linear", "spline"], help="the hint's path between given points")
    args = ap.parse_args()
    ckpt = Checkpoint.load(args.model)
    base = ckpt.denoiser.eval()
    probe = ControlProbe(args.data, load_text_encoder("minilm"), ControlConfig(), NoiseSchedule.named("cosine", 1000), ckpt.mean, ckpt.std)
    real = ckpt.mean + probe.x0 * ckpt.std
    truth = kinematics.recover_from_ric(real, probe.skeleton)
    b, t = probe.mask.shape
    generator = torch.Generator().manual_seed(0)
    console = Console()
    for level in args.levels:
        tm = level_mask(level, probe.mask, generator)
        controls = Controls(truth[:, :, 0] * tm[..., None], tm, torch.zeros(b, t, 22, 3), torch.zeros(b, t, dtype=torch.bool))
        hint = feature_hints(controls, resolve(probe.skeleton), ckpt.mean, ckpt.std, path=args.path)[..., :4]
        table = Table(title=f"trajectory at {level} of the frames: x0 pelvis error (m) at those frames")
        table.add_column("t / moved")
        for w in SHARES:
            table.add_column(f"w = {w}", justify="right")
        with torch.no_grad():
            for step, x_t in probe.noisy.items():
                pred = base(x_t, torch.full((b,), step), probe.text, probe.mask)
                for name, dims in GROUPS.items():
                    cells = []
                    for w in SHARES:
                        moved = pred.clone()
                        moved[..., dims] = pred[..., dims] + w * (hint[..., dims] - pred[..., dims])
                        pelvis = kinematics.recover_from_ric(moved * ckpt.std + ckpt.mean, probe.skeleton)[..., 0, :]
                        cells.append(f"{float((pelvis - truth[:, :, 0]).norm(dim=-1)[tm].mean()):.3f}")
                    table.add_row(f"t = {step}, {name}", *cells)
        console.print(table)


if __name__ == "__main__":
    main()
