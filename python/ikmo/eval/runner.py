"""``evaluate``: generate for real test motions under every method and sparsity level, and
measure the results against the real motions.

Per replication: draw each test motion's caption and window as the field's test loader does
(seeded), recover its joints, build the controls of every level from them, generate with
every method (all levels of a method in length-sorted batches; the same batches, noise seeds,
R-precision batches and diversity pairs for every method, so differences between methods are
not sampling noise of the protocol), embed with the evaluator and compute the metrics. Real
motions of the whole split, embedded once and cached, are the FID reference.
"""

from __future__ import annotations

import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from ikmo import kinematics
from ikmo.control import Controls
from ikmo.data import layout
from ikmo.errors import CheckpointError, DataError, MissingResourceError
from ikmo.eval import metrics as M
from ikmo.eval.controls import EvalControls, cleaned_foot_skating, evaluate_controls, sample_eval_controls
from ikmo.eval.evaluator import Evaluator, dataset_fingerprint, fingerprint_key
from ikmo.eval.protocol import EvalProtocol, Method
from ikmo.paths import cache_dir
from ikmo.utils.atomic import atomic_path

MEAN_LEVEL = "mean"


# --- the data and the model --------------------------------------------------------------------


def default_data_for(meta: dict[str, Any], model: str | os.PathLike[str]) -> Path:
    """The folder the checkpoint was trained on, if it is here (else the prepared default)."""
    recorded = meta.get("data") or ""
    candidates = []
    if recorded:
        candidates += [Path(recorded), cache_dir() / "data" / Path(recorded).name]
    candidates.append(cache_dir() / "data" / "open+bandai2")
    for c in candidates:
        if (c / "test.txt").is_file() and (c / layout.MEAN_FILE).is_file():
            return c
    raise MissingResourceError(
        f"{model} was trained on {recorded or 'an unrecorded dataset'}, which is not here (looked in "
        f"{', '.join(str(c) for c in dict.fromkeys(candidates))}); prepare it with `ikmo data prepare` or pass --data DIR"
    )


def check_model_fits_data(model_cfg, model_path: Path, data: Path, feature_dim: int, skeleton: str) -> None:
    if model_cfg.feature_dim != feature_dim:
        raise CheckpointError(
            f"{model_path / 'config.json'}: the model makes {model_cfg.feature_dim}-dim features ({model_cfg.skeleton}), "
            f"but {data / layout.MEAN_FILE} says the data has {feature_dim}-dim features ({skeleton}); "
            "evaluate a model on the kind of data it was trained on"
        )


class Pipelines:
    """The checkpoint's pipelines, one per stored ControlNet variant, loaded on first use."""

    def __init__(self, path: Path, device: str = "cpu") -> None:
        from ikmo.model.checkpoint import Checkpoint

        self.path = path
        self.device = device
        self.main = Checkpoint.load(path)
        if self.main.controlnet is None:
            raise CheckpointError(
                f"{path}: a base model without a Motion ControlNet; evaluation needs a control checkpoint (ikmo train control)"
            )
        self.variants = Checkpoint.variants(path)
        self._pipes: dict[str | None, Any] = {}

    def missing(self, method: Method) -> str | None:
        """Why ``method`` cannot run on this checkpoint, or ``None``."""
        if method.variant is not None and method.variant not in self.variants:
            return (f"{self.path} has no variant {method.variant!r} (it has: {', '.join(self.variants) or 'none'}); "
                    f"train that ControlNet on the same base and store it with Checkpoint.add_variant(..., {method.variant!r}, ...)")
        return None

    def get(self, variant: str | None):
        from ikmo.model.checkpoint import Checkpoint
        from ikmo.pipeline import IKMoPipeline

        if variant not in self._pipes:
            ckpt = self.main if variant is None else Checkpoint.load(self.path, variant=variant)
            self._pipes[variant] = IKMoPipeline(ckpt, device=self.device)
        return self._pipes[variant]


# --- real motions ------------------------------------------------------------------------------


@dataclass
class RealSample:
    """One replication's real test windows and their captions."""

    items: list[int]
    ids: list[str]
    features: list[np.ndarray]  # de-normalised [T_i, D]
    lengths: list[int]
    captions: list[str]
    tokens: list[list[str]]
    joints: np.ndarray  # [B, T_max, J, 3], zero past each length

    @property
    def size(self) -> int:
        return len(self.items)


def _tokens_of(item: dict[str, Any]) -> list[str]:
    from ikmo.data.texts import tokenize

    return list(item["tokens"]) if item.get("tokens") else list(tokenize(item["caption"]))


def draw_sample(ds, items: list[int]) -> RealSample:
    """Caption and window of each item, drawn by the dataset's (seeded) generator."""
    feats, lengths, caps, toks, ids = [], [], [], [], []
    for i in items:
        it = ds[i]
        n = int(it["length"])
        feats.append(np.asarray(ds.denormalise(it["motion"][:n].numpy()), dtype=np.float32))
        lengths.append(n)
        caps.append(it["caption"])
        toks.append(_tokens_of(it))
        ids.append(it["id"])
    return RealSample(items, ids, feats, lengths, caps, toks, _joints(feats, lengths, ds.skeleton.n_joints))


def _pad(features: list[np.ndarray], lengths: list[int]) -> np.ndarray:
    t, d = max(lengths), features[0].shape[-1]
    out = np.zeros((len(features), t, d), dtype=np.float32)
    for i, f in enumerate(features):
        out[i, : lengths[i]] = f[: lengths[i]]
    return out


def _joints(features: list[np.ndarray], lengths: list[int], n_joints: int) -> np.ndarray:
    joints = kinematics.recover_joints(_pad(features, lengths), n_joints=n_joints)
    for i, n in enumerate(lengths):
        joints[i, n:] = 0.0
    return joints


def select_items(n_items: int, protocol: EvalProtocol) -> list[int]:
    """The test items a run evaluates: all, the first ``motions``, or ``motions`` spread evenly."""
    n = n_items if protocol.motions is None else min(protocol.motions, n_items)
    if protocol.first or n == n_items:
        return list(range(n))
    return [int(i * n_items / n) for i in range(n)]


def reference_statistics(ev: Evaluator, data: Path, fp: dict[str, Any], seed: int, progress: bool) -> dict[str, Any]:
    """FID reference: mean and covariance of the evaluator's embeddings of every test motion
    (one window each), cached on disk per evaluator, dataset and seed."""
    from ikmo.data.dataset import MotionDataset

    path = cache_dir() / "eval" / f"reference-{ev.identity}-{fingerprint_key(fp)}-s{seed}.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as z:
            return {"mu": z["mu"], "sigma": z["sigma"], "count": int(z["count"]), "cache": str(path), "cached": True}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = MotionDataset(data, "test", seed=seed, warn=False)
    embs, feats, lens = [], [], []
    for i in tqdm(range(len(ds)), desc="embed real test motions", disable=not progress, leave=False):
        it = ds[i]
        n = int(it["length"])
        feats.append(np.asarray(ds.denormalise(it["motion"][:n].numpy()), dtype=np.float32))
        lens.append(n)
        if len(feats) == 256 or i == len(ds) - 1:
            embs.append(ev.embed_motions(feats, lens))
            feats, lens = [], []
    emb = np.concatenate(embs)
    if emb.shape[0] < 2:
        raise DataError(f"{data}: the test split has {emb.shape[0]} usable motion(s); FID needs at least 2")
    mu, sigma = M.activation_statistics(emb)
    with atomic_path(path) as tmp:
        np.savez(tmp, mu=mu, sigma=sigma, count=np.int64(emb.shape[0]))
    return {"mu": mu, "sigma": sigma, "count": int(emb.shape[0]), "cache": str(path), "cached": False}


# --- generation --------------------------------------------------------------------------------


def _stack(parts: list[tuple[EvalControls, int]], frames: int, given: bool) -> Controls:
    rows = [(ec.given if given else ec.truth, i) for ec, i in parts]
    return Controls(
        torch.stack([c.traj[i, :frames] for c, i in rows]),
        torch.stack([c.traj_mask[i, :frames] for c, i in rows]),
        torch.stack([c.poses[i, :frames] for c, i in rows]),
        torch.stack([c.pose_mask[i, :frames] for c, i in rows]),
    )


#: Sample seeds of one evaluation seed are ``seed * SEED_STRIDE + job``: each motion's noise
#: depends on its own index only, not on the batch it lands in.
SEED_STRIDE = 1_000_003


def generation_options(method: Method, protocol: EvalProtocol, seed: int, seeds: list[int] | None = None):
    from ikmo.diffusion import FootPlantConfig, GuidanceConfig
    from ikmo.pipeline import GenerationOptions

    optimization = None
    if method.optimization is not None:
        optimization = GuidanceConfig(**{**protocol.guidance, **method.guidance, "objective": method.optimization})
    return GenerationOptions(steps=protocol.steps, guidance_scale=protocol.guidance_scale, eta=protocol.eta,
                             use_controlnet=method.use_controlnet, optimization=optimization,
                             foot_plant=FootPlantConfig() if method.foot_plant else None, seed=seed, seeds=seeds,
                             progress=False)


@dataclass
class Generated:
    features: list[np.ndarray]
    joints: np.ndarray  # [B, T_max, J, 3]


def generate_jobs(
    pipe, method: Method, jobs: list[tuple[EvalControls, int]], prompts: list[str], lengths: list[int],
    protocol: EvalProtocol, seed: int, bar,
) -> Generated:
    """Generate one motion per job (controls row, prompt, length) in length-sorted batches."""
    n = len(jobs)
    order = sorted(range(n), key=lambda k: (-lengths[k], k))
    feats: list[np.ndarray | None] = [None] * n
    j = pipe.skeleton.n_joints
    joints = np.zeros((n, max(lengths), j, 3), dtype=np.float32)
    for a in range(0, n, protocol.batch_size):
        chunk = order[a : a + protocol.batch_size]
        lens = [lengths[k] for k in chunk]
        controls = _stack([jobs[k] for k in chunk], max(lens), given=True)
        seeds = [seed * SEED_STRIDE + k for k in chunk]
        gen = pipe.generate([prompts[k] for k in chunk], lens, controls, generation_options(method, protocol, seed, seeds))
        # The sampler's own output: finishing (ikmo.finish) puts every pelvis on its path and
        # every keyframe in place by construction, so the finished motion's control errors
        # would not tell the methods apart; the tables report the sampler's.
        for row, k in enumerate(chunk):
            feats[k] = gen.raw_features[row, : lengths[k]]
            joints[k, : lengths[k]] = gen.raw_joints[row, : lengths[k]]
        bar.update(len(chunk))
    return Generated([f for f in feats if f is not None], joints)


# --- metrics -----------------------------------------------------------------------------------


def motion_metrics(
    motion_emb: np.ndarray, text_emb: np.ndarray, reference: dict[str, Any], protocol: EvalProtocol, rng_seed: list[int]
) -> dict[str, float]:
    rng = np.random.default_rng(rng_seed)
    match = M.r_precision(text_emb, motion_emb, rng, protocol.r_precision_batch)
    return {
        "fid": M.fid(motion_emb, (reference["mu"], reference["sigma"])),
        "r_precision_top1": match.r_precision[0],
        "r_precision_top2": match.r_precision[1],
        "r_precision_top3": match.r_precision[2],
        "matching_score": match.matching_score,
        "diversity": M.diversity(motion_emb, rng, protocol.diversity_pairs),
    }


@dataclass
class MethodResult:
    method: Method
    per_rep: list[dict[str, dict[str, float]]] = field(default_factory=list)  # rep → level → metric → value
    seconds: float = 0.0
    samples: int = 0


def _aggregate(per_rep: list[dict[str, dict[str, float]]], levels: tuple[str, ...]) -> dict[str, dict[str, M.Summary]]:
    out: dict[str, dict[str, M.Summary]] = {}
    names = sorted({k for rep in per_rep for lv in rep.values() for k in lv})
    for level in (*levels, MEAN_LEVEL):
        out[level] = {}
        for name in names:
            if level == MEAN_LEVEL:
                vals = [float(np.nanmean([rep[lv].get(name, np.nan) for lv in levels]))
                        if any(np.isfinite(rep[lv].get(name, np.nan)) for lv in levels) else np.nan for rep in per_rep]
            else:
                vals = [rep.get(level, {}).get(name, np.nan) for rep in per_rep]
            out[level][name] = M.summarize(vals)
    return out


REAL = Method("real", "Real", condition="-", optimization=None)


def evaluate(
    model: str | os.PathLike[str] | None,
    data: str | os.PathLike[str] | None,
    methods: list[Method],
    protocol: EvalProtocol,
    evaluator: Evaluator | None = None,
    *,
    evaluator_path: str | os.PathLike[str] | None = None,
    glove_dir: str | os.PathLike[str] | None = None,
    device: str = "cpu",
    progress: bool = True,
    log=print,
) -> dict[str, Any]:
    """Run the evaluation; returns the results (see :func:`ikmo.eval.report.write_results`)."""
    from ikmo.data.dataset import MotionDataset
    from ikmo.eval.evaluator import find_evaluator
    from ikmo.pipeline import default_checkpoint_path

    t_start = time.time()
    model_path = Path(model) if model is not None else default_checkpoint_path()
    if not (model_path / "config.json").is_file():
        hint = " (the shipped default model is not installed; pass --model CKPT)" if model is None else ""
        raise CheckpointError(f"{model_path}: no checkpoint there (missing config.json){hint}")
    pipes = Pipelines(model_path, device)
    data_path = Path(data) if data is not None else default_data_for(pipes.main.meta, model_path)
    layout.check_folder(data_path, "test")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = MotionDataset(data_path, "test", seed=protocol.seed, warn=False)
    skel = ds.skeleton
    check_model_fits_data(pipes.main.model_cfg, model_path, data_path, skel.feature_dim, skel.name)
    fp = dataset_fingerprint(data_path)
    ev = evaluator or find_evaluator(data_path, evaluator_path, glove_dir=glove_dir)
    if ev.cfg.feature_dim != skel.feature_dim:
        raise CheckpointError(
            f"evaluator {ev.source} reads {ev.cfg.feature_dim}-dim features, but {data_path} holds {skel.feature_dim}-dim ones"
        )
    notes: list[str] = []
    model_stats_match = bool(np.allclose(pipes.main.mean.numpy(), ds.mean) and np.allclose(pipes.main.std.numpy(), ds.std))
    if not model_stats_match:
        notes.append(f"the model's feature statistics differ from {data_path}'s Mean/Std: it was trained on other data")
    if ev.kind == "t2m":
        notes.append("the original T2M evaluator (GloVe) was used: numbers are on the published scale if the data is HumanML3D")
    else:
        notes.append("our evaluator (trained on this dataset, our text encoder instead of GloVe): numbers are comparable "
                     "between the rows of this run, not with published HumanML3D numbers")

    runnable, skipped = [], []
    for m in methods:
        why = pipes.missing(m)
        if why is None:
            runnable.append(m)
        else:
            skipped.append({"method": m.key, "label": m.label, "reason": why})
            log(f"skipping {m.key}: {why}")

    reference = reference_statistics(ev, data_path, fp, protocol.seed + 7777, progress)
    items = select_items(len(ds), protocol)
    n = len(items)
    if n < 2:
        raise DataError(f"{data_path}: the test split has {n} usable motion(s); evaluation needs at least 2")
    if n < protocol.r_precision_batch:
        notes.append(f"only {n} test motions per level: R-precision uses one batch of {n} (chance top-3 = {min(1, 3 / n):.3f})")
    if n < protocol.diversity_pairs:
        notes.append(f"diversity over {n} pairs (the protocol's {protocol.diversity_pairs} need as many motions)")
    mm_methods = [m for m in runnable if m.key in protocol.mm_methods and protocol.mm_motions > 0]
    mm_n = min(protocol.mm_motions, n)
    per_rep_total = len(runnable) * len(protocol.levels) * n + len(mm_methods) * mm_n * protocol.mm_repeats
    bar = tqdm(total=per_rep_total * protocol.replications, desc="eval", unit="motion", disable=not progress, dynamic_ncols=True)

    results = {m.key: MethodResult(m) for m in runnable}
    real = MethodResult(REAL)
    for rep in range(protocol.replications):
        sample = draw_sample(ds, items)
        text_emb = ev.embed_texts(sample.tokens)
        real_emb = ev.embed_motions(sample.features, sample.lengths)
        ecs: dict[str, tuple[EvalControls, EvalControls]] = {}
        for li, level in enumerate(protocol.levels):
            seed = protocol.seed * 1_000_003 + rep * 1009 + li * 17
            plain = sample_eval_controls(sample.joints, sample.lengths, level, torch.Generator().manual_seed(seed))
            rotated = sample_eval_controls(sample.joints, sample.lengths, level, torch.Generator().manual_seed(seed),
                                           rotate_degrees=protocol.rotation_degrees)
            ecs[level] = (plain, rotated)
        real_levels = {}
        for li, level in enumerate(protocol.levels):
            r = motion_metrics(real_emb, text_emb, reference, protocol, [protocol.seed, rep, li])
            r.update(evaluate_controls(sample.joints, sample.lengths, ecs[level][0].truth, skel))
            real_levels[level] = r
        real.per_rep.append(real_levels)

        gen_seed = protocol.seed * 7919 + rep * 101
        for m in runnable:
            bar.set_postfix_str(m.key)
            pipe = pipes.get(m.variant)
            jobs, prompts, lengths = [], [], []
            for level in protocol.levels:
                ec = ecs[level][1 if m.eval_rotations else 0]
                for i in range(n):
                    jobs.append((ec, i))
                    prompts.append(sample.captions[i])
                    lengths.append(sample.lengths[i])
            t0 = time.time()
            gen = generate_jobs(pipe, m, jobs, prompts, lengths, protocol, gen_seed, bar)
            results[m.key].seconds += time.time() - t0
            levels_out = {}
            for li, level in enumerate(protocol.levels):
                sl = slice(li * n, (li + 1) * n)
                feats = gen.features[sl]
                emb = ev.embed_motions(feats, sample.lengths)
                r = motion_metrics(emb, text_emb, reference, protocol, [protocol.seed, rep, li])
                r.update(evaluate_controls(gen.joints[sl], sample.lengths, ecs[level][0].truth, skel))
                r["skating_ratio_cleaned"] = cleaned_foot_skating(gen.joints[sl], feats, sample.lengths, skel)
                levels_out[level] = r
            if m in mm_methods:
                t0 = time.time()
                mm = _multimodality(pipe, m, ev, sample, ecs[protocol.mm_level][1 if m.eval_rotations else 0],
                                    protocol, mm_n, gen_seed + 50_000, bar)
                results[m.key].seconds += time.time() - t0
                for level in protocol.levels:
                    levels_out[level]["multimodality"] = mm if level == protocol.mm_level else np.nan
            results[m.key].per_rep.append(levels_out)
            results[m.key].samples += len(jobs) + (mm_n * protocol.mm_repeats if m in mm_methods else 0)
    bar.close()

    rows = []
    for res in (real, *results.values()):
        agg = _aggregate(res.per_rep, protocol.levels)
        for level, mets in agg.items():
            rows.append({"method": res.method.key, "label": res.method.label, "condition": res.method.condition,
                         "variant": res.method.variant, "eval_rotations": res.method.eval_rotations, "level": level,
                         "metrics": {k: v.to_dict() for k, v in mets.items()}})
    name = "default" if model is None else model_path.name
    return {
        "format": "ikmo-eval-results",
        "version": 1,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "model": {"name": name, "path": str(model_path), "variants": pipes.variants, "meta": _jsonable(pipes.main.meta),
                  "model_config": pipes.main.model_cfg.to_dict()},
        "data": {**fp, "split": "test", "test_items": len(ds), "evaluated_items": n, "ids": sample.ids},
        "evaluator": {"kind": ev.kind, "source": ev.source, "identity": ev.identity, "config": ev.cfg.to_dict(),
                      "trained_on": ev.dataset, "meta": _jsonable(ev.meta)},
        "reference": {"count": reference["count"], "cache": reference["cache"]},
        "protocol": protocol.to_dict(),
        "methods": [m.to_dict() for m in runnable],
        "skipped": skipped,
        "control_targets": CONTROL_TARGETS,
        "notes": notes,
        "timing": {"total_seconds": round(time.time() - t_start, 1), "torch_threads": torch.get_num_threads(),
                   "per_method": {k: {"generation_seconds": round(r.seconds, 1), "samples": r.samples,
                                      "seconds_per_sample": round(r.seconds / max(1, r.samples), 3)}
                                  for k, r in results.items()}},
        "rows": rows,
    }


CONTROL_TARGETS = (
    "Traj.err/Loc.err/Avg.err count the pelvis at trajectory frames (target: the trajectory point) and every joint "
    "at keyframes (target: the real pose placed by Align: onto the trajectory point, else onto the generated pelvis "
    "x/z); Pose Dist is pelvis-centred at keyframes; targets are the unrotated real motion"
)


def _multimodality(pipe, method: Method, ev: Evaluator, sample: RealSample, ec: EvalControls, protocol: EvalProtocol,
                   mm_n: int, seed: int, bar) -> float:
    """Multimodality at ``protocol.mm_level``: ``mm_repeats`` samples for each of the first
    ``mm_n`` texts, each with that text's controls."""
    jobs, prompts, lengths = [], [], []
    for i in range(mm_n):
        for _ in range(protocol.mm_repeats):
            jobs.append((ec, i))
            prompts.append(sample.captions[i])
            lengths.append(sample.lengths[i])
    gen = generate_jobs(pipe, method, jobs, prompts, lengths, protocol, seed, bar)
    emb = ev.embed_motions(gen.features, lengths).reshape(mm_n, protocol.mm_repeats, -1)
    return M.multimodality(emb, np.random.default_rng([protocol.seed, 99]), protocol.mm_pairs)


def _jsonable(obj: Any) -> Any:
    import json

    try:
        json.dumps(obj)
        return obj
    except TypeError:
        return json.loads(json.dumps(obj, default=str))
