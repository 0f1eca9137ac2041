"""How far the output gate opens the root, and the x0 pelvis error that follows, on the
validation motions of each source with the whole trajectory given (one denoiser call per noise
level, the training diagnostics' probe): tells a ControlNet that does not follow an unseen
source's paths at all from one that follows them in a single step but loses them over a chain
(`benchmarks.gate_chain` follows the gate over the chain itself).

    python -m benchmarks.gate_probe CHECKPOINT [CHECKPOINT ...] [--sources bandai2 open] [--motions 24]
"""

from __future__ import annotations

import argparse

import torch

from ikmo.diffusion.schedule import NoiseSchedule
from ikmo.model.checkpoint import Checkpoint
from ikmo.paths import cache_dir
from ikmo.text import load_text_encoder
from ikmo.train import diagnostics


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("models", nargs="+")
    ap.add_argument("--sources", nargs="+", default=["bandai2", "open"], help="prepared folders under $IKMO_CACHE/data")
    ap.add_argument("--motions", type=int, default=24)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    encoder = load_text_encoder("minilm")
    for path in args.models:
        ckpt = Checkpoint.load(path)
        if ckpt.controlnet is None or not ckpt.control_cfg.output_gate:
            raise SystemExit(f"{path}: no ControlNet with an output gate")
        schedule = NoiseSchedule.named(ckpt.model_cfg.noise_schedule, ckpt.model_cfg.diffusion_steps)
        for source in args.sources:
            probe = diagnostics.ControlProbe(str(cache_dir() / "data" / source), encoder, ckpt.control_cfg, schedule,
                                             ckpt.mean, ckpt.std, motions=args.motions)  # fmt: skip
            gates: list[torch.Tensor] = []
            hook = ckpt.controlnet.gate.linear.register_forward_hook(lambda _m, _i, out, seen=gates: seen.append(out[..., 0].clamp(0, 1)))
            found = probe.measure(ckpt.denoiser, ckpt.controlnet)
            hook.remove()
            errors = " / ".join(f"{found[f'pelvis_err_t{t}']:.3f}" for t in (100, 500, 900))
            opened = " / ".join(f"{float(g[probe.mask].mean()):.2f}" for g in gates)
            print(f"{path} on {source}: x0 pelvis error (m) at t = 100/500/900 {errors}; root gate {opened}")


if __name__ == "__main__":
    main()
