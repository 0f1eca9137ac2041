"""How far the output gate opens the root over the sampler's chain, and how far the pelvis of the
sampler output (Motion Optimization off) drifts from the real one, on the evaluation's own
motions and controls (one seed, one level). With ``--open-root`` the root gate is held fully open
where the root hint is given: if the drift then vanishes, the misses come from the gate closing,
not from the hint or the chain.

    python -m benchmarks.gate_chain CHECKPOINT --exclude-source bandai2 [--level every10] [--open-root]
"""

from __future__ import annotations

import argparse
import functools
import itertools
from pathlib import Path

import numpy as np
import torch

from ikmo import control_hints
from ikmo.eval import runner
from ikmo.eval.protocol import ABLATIONS, PROTOCOLS
from ikmo.eval.selection import item_infos
from ikmo.model import gate as gate_module
from ikmo.paths import cache_dir

FRAME_BINS = (0, 50, 100, 150, 196)


def hold_root_gate_open() -> None:
    """Patch :class:`HintGate` so that its root weight is 1 wherever the root hint counts."""
    gate_forward = gate_module.HintGate.forward

    def forward(self, hint, hidden, noise_level):
        blend = gate_forward(self, hint, hidden, noise_level)
        root_w = control_hints.hint_parts(hint, self.n_joints)[self.root_extent]
        return functools.partial(blend.func, **{**blend.keywords, "root_w": root_w})

    gate_module.HintGate.forward = forward


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model")
    ap.add_argument("--data", default=str(cache_dir() / "data" / "open+bandai2"))
    ap.add_argument("--exclude-source", action="append", default=[])
    ap.add_argument("--level", default="every10")
    ap.add_argument("--motions", type=int, default=16)
    ap.add_argument("--open-root", action="store_true", help="hold the root gate fully open")
    args = ap.parse_args()
    torch.set_num_threads(1)
    if args.open_root:
        hold_root_gate_open()
    protocol = PROTOCOLS["default"].with_overrides(motions=args.motions, seeds=1, levels=(args.level,), mm_level=args.level,
                                                   exclude_sources=tuple(args.exclude_source))  # fmt: skip
    _, pipes, data, ds = runner.open_model_and_data(args.model, Path(args.data), protocol.seed)
    items = runner.select_items(item_infos(data, ds.ids, [ds.captions(i) for i in range(len(ds))]), protocol)
    seed = runner.prepare_seed(ds, items, protocol, 0)
    pipe = pipes.get(None)
    if getattr(pipe.controlnet, "gate", None) is None:
        raise SystemExit(f"{args.model}: no ControlNet with an output gate")
    lengths, frames = seed.sample.lengths, max(seed.sample.lengths)
    rows = list(range(len(items)))
    given = runner._cat([runner._rows_of(seed.plain[0].given, [i], frames) for i in rows])
    opened: list[torch.Tensor] = []
    hook = pipe.controlnet.gate.linear.register_forward_hook(lambda _m, _i, out: opened.append(out[0, :, 0].clamp(0, 1)))
    options = runner.generation_options(ABLATIONS["no-optimization"], protocol, [seed.noise[0][i] for i in rows])
    gen = pipe.generate([seed.sample.captions[i] for i in rows], lengths, given, options)
    hook.remove()
    error = np.linalg.norm(np.asarray(gen.raw_joints)[:, :, 0] - seed.sample.joints[:, :frames, 0], axis=-1)
    steps = len(opened) // len(rows)  # per sampler step, one denoiser call per motion (conditional half first)
    print(f"{args.model}, level {args.level}{', root gate held open' if args.open_root else ''}: "
          f"{len(rows)} motions, {steps} sampler steps")
    for i, n in enumerate(lengths):
        gates = " ".join(f"{float(g[:n].mean()):.2f}" for g in opened[i :: len(rows)])
        print(f"  {seed.sample.ids[i][:40]:40s} {n:3d} frames  pelvis error mean {error[i, :n].mean():6.3f} m, "
              f"last frame {error[i, n - 1]:6.3f} m  root gate per step {gates}")
    valid = np.arange(frames)[None] < np.asarray(lengths)[:, None]
    for a, b in itertools.pairwise(FRAME_BINS):
        if valid[:, a:b].any():
            print(f"  frames {a:3d}-{b:3d}: pelvis error {error[:, a:b][valid[:, a:b]].mean():.3f} m")


if __name__ == "__main__":
    main()
