"""How long `ikmo eval` takes here: generation seconds per motion for every method, measured in
one run, and the projected time of a protocol's evaluation (its methods, levels and seeds).

The model is a randomly initialised checkpoint of the shipped default's size (the ``cpu``
preset, with ``single`` and ``no-rotation`` variants): sampling and Motion Optimization cost
the same whatever the weights. Lengths are those of the prepared corpus's test motions when
it is there (``ikmo data prepare``), else of a synthetic set. Run:

    nice -n 10 python benchmarks/eval_throughput.py [--motions 8] [--threads N] [--protocol default] [--rotations]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch


def _random_checkpoint(folder: Path, data: Path) -> Path:
    from ikmo.data.dataset import MotionDataset
    from ikmo.model import PRESETS, ControlConfig, MotionControlNet, MotionDenoiser
    from ikmo.model.checkpoint import Checkpoint

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = MotionDataset(data, "test", warn=False)
    torch.manual_seed(0)
    cfg = PRESETS["cpu"]
    den = MotionDenoiser(cfg).eval()

    def ckpt(**control) -> Checkpoint:
        cc = ControlConfig(**control)
        net = MotionControlNet.from_denoiser(den, cc, ds.skeleton.n_joints)
        for p in net.parameters():  # a trained ControlNet's zero layers are not zero
            p.data.add_(0.01 * torch.randn_like(p))
        return Checkpoint(cfg, den, torch.from_numpy(ds.mean), torch.from_numpy(ds.std), cc, net.eval(), meta={"data": str(data)})

    main = ckpt()
    path = main.save(folder / "model")
    main.add_variant(path, "single", ckpt(mode="single"))
    main.add_variant(path, "no-rotation", ckpt(pose_rotation_deg=0.0))
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--motions", type=int, default=8, help="test motions measured per level")
    ap.add_argument("--protocol", default="default")
    ap.add_argument("--rotations", action="store_true", help="add the rotation study's methods")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--data", type=Path, default=None, help="dataset folder (default: the prepared corpus)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    from ikmo.eval.evaluator import PRESETS as EV_PRESETS
    from ikmo.eval.evaluator import Evaluator, dataset_fingerprint
    from ikmo.eval.protocol import PROTOCOLS, select_methods
    from ikmo.eval.runner import evaluate
    from ikmo.eval.words import SentenceWordVectors
    from ikmo.paths import cache_dir

    tmp = Path(tempfile.mkdtemp(prefix="ikmo-eval-bench-"))
    data = args.data or cache_dir() / "data" / "open+bandai2"
    if not (data / "test.txt").is_file():
        import sys

        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from tests.test_eval_fixtures import make_class_dataset

        data = make_class_dataset(tmp / "data", per_class=12, frames=(80, 196))
        print(f"(the prepared corpus is absent: synthetic lengths 80-196 frames in {data})")
    model = _random_checkpoint(tmp, data)
    words = SentenceWordVectors()
    from dataclasses import replace

    ev_cfg = replace(EV_PRESETS["cpu"], dim_word=words.dim)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from ikmo.data.dataset import MotionDataset

        ds = MotionDataset(data, "test", warn=False)
    ev = Evaluator.build(ev_cfg, ds.mean, ds.std, words=words, dataset=dataset_fingerprint(data)).eval()
    full = PROTOCOLS[args.protocol]
    proto = full.with_overrides(motions=args.motions, mm_motions=min(full.mm_motions, args.motions), seeds=1)
    methods = select_methods(None, rotations=args.rotations)
    t0 = time.time()
    res = evaluate(model, data, methods, proto, ev, progress=True, log=lambda m: None)
    wall = time.time() - t0
    per = res["timing"]["per_method"]
    gen_total = sum(v["generation_seconds"] for v in per.values())
    overhead = wall - gen_total
    n_full = min(full.motions or len(ds), len(ds))
    measured = {k: args.motions * len(proto.levels) + (proto.mm_motions * proto.mm_repeats if k in proto.mm_methods else 0)
                for k in per}
    rate = {k: v["generation_seconds"] / measured[k] for k, v in per.items()}
    base = rate["no-optimization"]
    print(f"\nmeasured on {torch.get_num_threads()} torch thread(s), {args.motions} motions × {len(proto.levels)} levels per "
          f"method, {proto.steps or 'all'} steps; test lengths mean {np.mean(ds.lengths):.0f} frames")
    print(f"{'method':<18}{'s/motion':>10}{'× no-opt':>10}{'projected s':>13}")
    projected = 0.0
    for key in per:
        samples = n_full * len(full.levels) * full.seeds + (full.mm_motions * full.mm_repeats if key in full.mm_methods else 0)
        secs = rate[key] * samples
        projected += secs
        print(f"{key:<18}{rate[key]:>10.3f}{rate[key] / base:>10.2f}{secs:>13.0f}")
    scale = n_full * full.seeds / args.motions
    projected += overhead * scale  # embeddings and metrics grow with the motions too
    print(f"overhead (load, embeddings, metrics) measured {overhead:.0f} s")
    print(f"projected `ikmo eval` with protocol {args.protocol!r} ({n_full} motions/level, {full.seeds} seed(s)): "
          f"{projected / 60:.1f} min")


if __name__ == "__main__":
    main()
