"""``evaluate``: generate for real test motions under every method, sparsity level and seed,
measure what users receive (the finished motion) and the sampler's own output, and summarise
with intervals and paired comparisons.

Pairing. For a seed ``s`` every motion gets its caption and window, its control frames and
its initial noise from generators seeded by ``(protocol seed, s, level, item)``: the same for
every method, independent of the batch a motion lands in, of the number of ranks and of which
other motions are evaluated. Differences between methods are therefore not sampling luck, and
two identical methods differ by exactly zero.

Work is cut into shards (one method, one seed, ``batch_size`` motions) kept on disk, so an
interrupted run resumes, and ``torchrun`` ranks share them out (``ikmo.eval.distributed``).
"""

from __future__ import annotations

import os
import platform
import time
import warnings
from dataclasses import dataclass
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
from ikmo.eval import records, stats
from ikmo.eval.controls import EvalControls, sample_eval_controls
from ikmo.eval.distributed import Ranks, gather
from ikmo.eval.evaluator import Evaluator, dataset_fingerprint, fingerprint_key
from ikmo.eval.protocol import EvalProtocol, Method
from ikmo.eval.selection import ItemInfo, item_infos, stratified_items
from ikmo.eval.shards import ShardStore, code_fingerprint, identity
from ikmo.paths import cache_dir
from ikmo.utils.atomic import atomic_path
from ikmo.utils.digest import file_sha256

MEAN_LEVEL = "mean"
#: Rows that are not a method: the real motions and the linear interpolation of their controls.
REAL = Method("real", "Real", condition="-", optimization=None)
INTERPOLATION = Method("interpolation", "Interpolation (of the controls)", condition="-", optimization=None)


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


def open_model_and_data(model: str | os.PathLike[str] | None, data: str | os.PathLike[str] | None, seed: int,
                        device: str = "cpu") -> tuple[Path, Pipelines, Path, Any]:
    """The checkpoint (default: the shipped one), its pipelines, the test split it is judged on
    (default: the data it was trained on) as a ``MotionDataset``; refused when they do not fit."""
    from ikmo.data.dataset import MotionDataset
    from ikmo.pipeline import default_checkpoint_path

    model_path = Path(model) if model is not None else default_checkpoint_path()
    if not (model_path / "config.json").is_file():
        hint = " (the shipped default model is not installed; pass --model CKPT)" if model is None else ""
        raise CheckpointError(f"{model_path}: no checkpoint there (missing config.json){hint}")
    pipes = Pipelines(model_path, device)
    data_path = Path(data) if data is not None else default_data_for(pipes.main.meta, model_path)
    layout.check_folder(data_path, "test")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = MotionDataset(data_path, "test", seed=seed, warn=False)
    check_model_fits_data(pipes.main.model_cfg, model_path, data_path, ds.skeleton.feature_dim, ds.skeleton.name)
    return model_path, pipes, data_path, ds


class Pipelines:
    """The checkpoint's pipelines, one per stored ControlNet variant, loaded on first use."""

    def __init__(self, path: Path, device: str = "cpu") -> None:
        from ikmo.model.checkpoint import Checkpoint

        self.path = path
        self.device = device
        self.main = Checkpoint.load(path)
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


# --- real motions and their controls -----------------------------------------------------------


def seed_of(*parts: int | str) -> int:
    """A 63-bit seed from its parts (protocol seed, evaluation seed, level, item, ...)."""
    words = [p if isinstance(p, int) else int.from_bytes(str(p).encode()[:8].ljust(8, b"\0"), "little") for p in parts]
    return int(np.random.SeedSequence(words).generate_state(2, dtype=np.uint32).view(np.uint64)[0] >> np.uint64(1))


@dataclass
class RealSample:
    """One seed's real test windows and their captions (item i of ``items`` is position i)."""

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


def draw_sample(ds, items: list[int], seed: int | None = None) -> RealSample:
    """Caption and window of each item: drawn by the item's own generator seeded by
    ``(seed, item)``, or by the dataset's running generator when ``seed`` is None."""
    feats, lengths, caps, toks, ids = [], [], [], [], []
    for i in items:
        it = ds[i] if seed is None else ds.draw(i, np.random.default_rng([seed, i]))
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


def select_items(infos: list[ItemInfo], protocol: EvalProtocol) -> list[int]:
    """The test items a run evaluates, among those of the protocol's sources: the first
    ``motions`` (``--limit``), a stratified take-disjoint draw of ``motions``, or all."""
    kept = list(range(len(infos)))
    if protocol.sources or protocol.exclude_sources:
        present = sorted({info.source for info in infos})
        unknown = sorted((set(protocol.sources) | set(protocol.exclude_sources)) - set(present))
        if unknown:
            raise DataError(f"sources: {unknown} not in the test split; its sources are {present}")
        kept = [i for i, info in enumerate(infos)
                if (not protocol.sources or info.source in protocol.sources) and info.source not in protocol.exclude_sources]
        if len(kept) < 2:
            wanted = f"only {list(protocol.sources)}" if protocol.sources else f"all but {list(protocol.exclude_sources)}"
            raise DataError(f"sources: {len(kept)} test motion(s) left with {wanted} (the split has {present}); evaluation needs at least 2")
    if protocol.first:
        return kept[: protocol.motions or len(kept)]
    return [kept[i] for i in stratified_items([infos[i] for i in kept], protocol.motions, protocol.seed)]


def _cat(parts: list[Controls]) -> Controls:
    return Controls(*(torch.cat([getattr(p, f) for p in parts]) for f in ("traj", "traj_mask", "poses", "pose_mask")))


def sample_controls(sample: RealSample, level: str, seeds: list[int], rotate_degrees: float) -> EvalControls:
    """Each motion's controls at ``level`` from its own generator (``seeds``, one per motion)."""
    given, truth = [], []
    for i, s in enumerate(seeds):
        ec = sample_eval_controls(sample.joints[i : i + 1], sample.lengths[i : i + 1], level, torch.Generator().manual_seed(s),
                                  rotate_degrees=rotate_degrees)
        given.append(ec.given)
        truth.append(ec.truth)
    return EvalControls(_cat(given), _cat(truth), level)


def _rows_of(c: Controls, rows: list[int], frames: int) -> Controls:
    return Controls(c.traj[rows, :frames], c.traj_mask[rows, :frames], c.poses[rows, :frames], c.pose_mask[rows, :frames])


@dataclass
class SeedData:
    """Everything a seed's generation and measurement need, the same on every rank."""

    sample: RealSample
    plain: list[EvalControls]  # per level
    rotated: list[EvalControls]
    noise: list[list[int]]  # per level, per motion: the sampler seed


def prepare_seed(ds, items: list[int], protocol: EvalProtocol, s: int) -> SeedData:
    sample = draw_sample(ds, items, seed_of(protocol.seed, s, "window"))
    plain, rotated, noise = [], [], []
    for li, level in enumerate(protocol.levels):
        cseeds = [seed_of(protocol.seed, s, li, "controls", item) for item in items]
        plain.append(sample_controls(sample, level, cseeds, 0.0))
        rotated.append(sample_controls(sample, level, cseeds, protocol.rotation_degrees))
        noise.append([seed_of(protocol.seed, s, li, "noise", item) for item in items])
    return SeedData(sample, plain, rotated, noise)


# --- reference ---------------------------------------------------------------------------------


def reference_embeddings(ev: Evaluator, data: Path, fp: dict[str, Any], seed: int, progress: bool) -> tuple[np.ndarray, str]:
    """Embeddings of every test motion (one window each): the FID and KID reference, cached on
    disk per evaluator, dataset and seed."""
    from ikmo.data.dataset import MotionDataset

    path = cache_dir() / "eval" / f"reference-emb-{ev.identity}-{fingerprint_key(fp)}-s{seed}.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as z:
            return z["emb"], str(path)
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
    with atomic_path(path) as tmp:
        np.savez(tmp, emb=emb)
    return emb, str(path)


# --- generation --------------------------------------------------------------------------------


def generation_options(method: Method, protocol: EvalProtocol, seeds: list[int]):
    from ikmo.diffusion import FootPlantConfig, GuidanceConfig
    from ikmo.pipeline import GenerationOptions

    optimization = None
    if method.optimization is not None:
        optimization = GuidanceConfig(**{**protocol.guidance, **method.guidance, "objective": method.optimization})
    return GenerationOptions(steps=protocol.steps, guidance_scale=protocol.guidance_scale, cfg_min_t=protocol.cfg_min_t, eta=protocol.eta, smoothing=protocol.smoothing,
                             use_controlnet=method.use_controlnet, optimization=optimization,
                             foot_plant=FootPlantConfig() if method.foot_plant else None, seeds=seeds, progress=False)


def _padded(arr: np.ndarray, lengths: list[int], frames: int) -> np.ndarray:
    out = np.zeros((len(lengths), frames, *arr.shape[2:]), dtype=np.float32)
    for r, n in enumerate(lengths):
        out[r, :n] = arr[r, :n]
    return out


def measure_shard(ev: Evaluator, features: np.ndarray, joints: np.ndarray, real: np.ndarray, lengths: list[int],
                  truth: Controls, skeleton) -> dict[str, np.ndarray]:
    """Embeddings and per-motion metrics of one batch of motions (padded arrays)."""
    out = {"emb": ev.embed_motions([features[r, :n] for r, n in enumerate(lengths)], lengths)}
    for k, v in records.measure(_padded(joints, lengths, real.shape[1]), real, lengths, truth, skeleton).items():
        out[f"m.{k}"] = v
    return out


def generate_shard(pipe, method: Method, ev: Evaluator, sd: SeedData, jobs: list[tuple[int, int]], protocol: EvalProtocol,
                   skeleton) -> dict[str, np.ndarray]:
    """Generate and measure the ``jobs`` (level index, position) of one method and seed:
    ``{"finished.emb", "finished.m.<metric>", "raw.…"}``, one row per job."""
    sample = sd.sample
    lens = [sample.lengths[i] for _, i in jobs]
    frames = max(lens)
    given_parts, truth_parts = [], []
    for li, i in jobs:
        ec = (sd.rotated if method.eval_rotations else sd.plain)[li]
        given_parts.append(_rows_of(ec.given, [i], frames))
        truth_parts.append(_rows_of(sd.plain[li].truth, [i], frames))
    given, truth = _cat(given_parts), _cat(truth_parts)
    seeds = [sd.noise[li][i] for li, i in jobs]
    gen = pipe.generate([sample.captions[i] for _, i in jobs], lens, given, generation_options(method, protocol, seeds))
    real = np.stack([sample.joints[i, :frames] for _, i in jobs])
    out = {}
    for stage, feats, joints in (("finished", gen.features, gen.joints), ("raw", gen.raw_features, gen.raw_joints)):
        for k, v in measure_shard(ev, np.asarray(feats), np.asarray(joints), real, lens, truth, skeleton).items():
            out[f"{stage}.{k}"] = v
    return out


def multimodality_shard(pipe, method: Method, ev: Evaluator, sd: SeedData, protocol: EvalProtocol, mm_n: int) -> dict[str, np.ndarray]:
    """``mm_repeats`` samples for each of the first ``mm_n`` motions at ``mm_level``: their
    embeddings ``[mm_n, repeats, dim]`` (finished motions)."""
    li = list(protocol.levels).index(protocol.mm_level)
    ec = (sd.rotated if method.eval_rotations else sd.plain)[li]
    rows = [i for i in range(mm_n) for _ in range(protocol.mm_repeats)]
    lens = [sd.sample.lengths[i] for i in rows]
    seeds = [seed_of(protocol.seed, "mm", r % protocol.mm_repeats, sd.sample.items[i]) for r, i in enumerate(rows)]
    given = _rows_of(ec.given, rows, max(lens))
    gen = pipe.generate([sd.sample.captions[i] for i in rows], lens, given, generation_options(method, protocol, seeds))
    emb = ev.embed_motions([gen.features[r, :n] for r, n in enumerate(lens)], lens)
    return {"mm.emb": emb.reshape(mm_n, protocol.mm_repeats, -1)}


def plan_shards(methods: list[Method], protocol: EvalProtocol, n: int) -> list[tuple[str, Method, int, list[tuple[int, int]]]]:
    """Every shard of a run: (name, method, seed, jobs). The same list on every rank."""
    jobs = [(li, i) for li in range(len(protocol.levels)) for i in range(n)]
    out = []
    for m in methods:
        for s in range(protocol.seeds):
            for c, a in enumerate(range(0, len(jobs), protocol.batch_size)):
                out.append((f"{m.key}-{identity(m.to_dict())[:8]}-s{s}-{c:04d}", m, s, jobs[a : a + protocol.batch_size]))
    return out


# --- aggregation -------------------------------------------------------------------------------


@dataclass
class RowData:
    """One row of the report: its embeddings ``[S, L, n, dim]`` and per-motion metrics
    ``{name: [S, L, n]}`` (S seeds, L levels, n motions)."""

    method: Method
    stage: str  # "finished", "raw" or "-" (real, interpolation)
    emb: np.ndarray
    values: dict[str, np.ndarray]
    multimodality: float = float("nan")

    @property
    def key(self) -> str:
        return self.method.key if self.stage in ("finished", "-") else f"{self.method.key}@{self.stage}"


class Aggregator:
    """Summaries, bootstrap replicates and comparisons of the rows of one run."""

    def __init__(self, protocol: EvalProtocol, ref: stats.Reference, text_emb: list[np.ndarray], keys: list[str], n: int,
                 sources: list[str]) -> None:
        self.p = protocol
        self.ref = ref
        self.text_emb = text_emb  # per seed [n, dim]
        self.sources = sources
        self.batches = [[stats.r_precision_batches(keys, [protocol.seed, s, li, 7], protocol.r_precision_batch)
                         for li in range(len(protocol.levels))] for s in range(protocol.seeds)]
        self.idx = stats.bootstrap_indices(n, protocol.bootstrap, protocol.seed)
        self.set_idx = stats.half_samples(n, protocol.bootstrap_sets, protocol.seed)
        self.replicates: dict[str, dict[str, np.ndarray]] = {}
        self.estimates: dict[str, dict[str, float]] = {}

    def match(self, row: RowData, text_emb: list[np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """R-precision hits and matching distances of each pair ``[S, L, n]`` (own captions, or
        ``text_emb`` per seed)."""
        texts = self.text_emb if text_emb is None else text_emb
        out = {k: np.full(row.emb.shape[:3], np.nan) for k in stats.MATCH_KEYS}
        for s in range(row.emb.shape[0]):
            for li in range(row.emb.shape[1]):
                for k, v in stats.match_values(texts[s], row.emb[s, li], self.batches[s][li]).items():
                    out[k][s, li] = v
        return out

    def _distribution(self, emb: np.ndarray, s: int, li: int) -> dict[str, float]:
        return stats.distribution(emb, self.ref, self.p.diversity_pairs, [self.p.seed, s, li, 11])

    def summarise(self, row: RowData) -> list[dict[str, Any]]:
        """The row's metrics per level and over levels (``mean``): ``{mean, ci95, lo, hi, values}``."""
        values = {**row.values, **self.match(row)}
        s_n, l_n = row.emb.shape[:2]
        levels = list(self.p.levels)
        out: dict[str, dict[str, dict[str, Any]]] = {lv: {} for lv in (*levels, MEAN_LEVEL)}
        for name, v in values.items():
            for li, lv in enumerate(levels):
                sub = v[:, li : li + 1]
                out[lv][name] = _summary([stats.per_motion_estimate(sub[s : s + 1]) for s in range(s_n)],
                                         stats.per_motion_replicates(sub, self.idx))
            reps = stats.per_motion_replicates(v, self.idx)
            out[MEAN_LEVEL][name] = _summary([stats.per_motion_estimate(v[s : s + 1]) for s in range(s_n)], reps)
            self._keep(row.key, name, out[MEAN_LEVEL][name]["mean"], reps)
        dist = np.array([[list(self._distribution(row.emb[s, li], s, li).values()) for li in range(l_n)] for s in range(s_n)])
        reps = np.zeros((len(self.set_idx), l_n, len(stats.DISTRIBUTION_KEYS)))
        for r, idx in enumerate(self.set_idx):
            for li in range(l_n):
                reps[r, li] = np.mean([list(self._distribution(row.emb[s, li, idx], s, li).values()) for s in range(s_n)], axis=0)
        for k, name in enumerate(stats.DISTRIBUTION_KEYS):
            for li, lv in enumerate(levels):
                out[lv][name] = _summary(list(dist[:, li, k]), reps[:, li, k], spread=True)
            out[MEAN_LEVEL][name] = _summary(list(dist[:, :, k].mean(axis=1)), reps[:, :, k].mean(axis=1), spread=True)
            self._keep(row.key, name, out[MEAN_LEVEL][name]["mean"], reps[:, :, k].mean(axis=1))
        if np.isfinite(row.multimodality):
            out[self.p.mm_level]["multimodality"] = _summary([row.multimodality], np.array([]))
            out[MEAN_LEVEL]["multimodality"] = _summary([row.multimodality], np.array([]))
        m = row.method
        return [{"method": row.key, "label": m.label if row.stage != "raw" else f"{m.label} — sampler output",
                 "stage": row.stage, "condition": m.condition, "variant": m.variant, "eval_rotations": m.eval_rotations,
                 "level": lv, "metrics": mets} for lv, mets in out.items()]

    def _keep(self, row: str, name: str, estimate: float, reps: np.ndarray) -> None:
        self.estimates.setdefault(row, {})[name] = estimate
        self.replicates.setdefault(row, {})[name] = reps

    def comparison(self, a: str, b: str, name: str) -> stats.Comparison | None:
        if name not in self.replicates.get(a, {}) or name not in self.replicates.get(b, {}):
            return None
        ra, rb = self.replicates[a][name], self.replicates[b][name]
        if ra.shape != rb.shape:
            return None
        return stats.compare(name, a, b, MEAN_LEVEL, self.estimates[a][name], self.estimates[b][name], ra, rb,
                             spread=name in stats.DISTRIBUTION_KEYS)

    def per_source(self, row: RowData, names: tuple[str, ...]) -> dict[str, dict[str, dict[str, Any]]]:
        """Per-motion metrics and R-precision per source (mean over levels and seeds)."""
        values = {**{k: row.values[k] for k in names if k in row.values}, **self.match(row)}
        out = {}
        for source in sorted(set(self.sources)):
            pos = np.array([i for i, s in enumerate(self.sources) if s == source])
            idx = stats.bootstrap_indices(pos.size, min(self.p.bootstrap, 400), self.p.seed)
            out[source] = {"motions": int(pos.size)}
            for name, v in values.items():
                sub = v[:, :, pos]
                out[source][name] = _summary([stats.per_motion_estimate(sub[s : s + 1]) for s in range(sub.shape[0])],
                                             stats.per_motion_replicates(sub, idx))
        return out


def _summary(per_seed: list[float], reps: np.ndarray, spread: bool = False) -> dict[str, Any]:
    """Mean over seeds and the 95 % interval from the replicates: their percentiles (bootstrap),
    or with ``spread`` the mean ± 1.96 of their standard deviation (half-samples, whose centre
    is biased by the smaller size but whose spread is the full sample's)."""
    vals = np.asarray(per_seed, dtype=np.float64)
    finite = vals[np.isfinite(vals)]
    mean = float(finite.mean()) if finite.size else float("nan")
    reps = reps[np.isfinite(reps)] if reps.size else reps
    if reps.size >= 10 and spread:
        ci = 1.96 * float(reps.std(ddof=1))
        lo, hi = mean - ci, mean + ci
    elif reps.size >= 10:
        lo, hi = (float(x) for x in np.percentile(reps, [2.5, 97.5]))
        ci = (hi - lo) / 2
    else:
        lo = hi = ci = float("nan")
    return {"mean": mean, "ci95": ci, "lo": lo, "hi": hi, "values": [float(x) for x in vals]}


#: Metrics compared between rows (the report's tests and the Holm family).
COMPARE_KEYS = ("fid", "kid", "r_precision_top3", "r_precision_top1", "diversity", "avg_err", "traj_err_50", "pose_dist",
                "skating_ratio", "jerk", "foot_penetration", "foot_float", "feet_below_floor", "bone_cv", "keyframe_jerk",
                "inbetween_error_local", "inbetween_error")
REALISM_COMPARE = ("jerk", "foot_penetration", "foot_float", "feet_below_floor", "bone_cv", "keyframe_jerk", "skating_ratio")


def comparisons(agg: Aggregator, rows: list[RowData], margins: dict[str, float]) -> list[dict[str, Any]]:
    """Every comparison of a report, Holm-corrected together: each method against the full
    model, the full model's finished motion against its sampler output, the full model against
    Interpolation (in-betweening) and against Real (realism)."""
    keys = {r.key for r in rows}
    base = "ours" if "ours" in keys else next((r.key for r in rows if r.stage == "finished"), None)
    plan: list[tuple[str, str, tuple[str, ...]]] = []
    if base is not None:
        for r in rows:
            if r.stage == "finished" and r.key != base:
                plan.append((base, r.key, COMPARE_KEYS))
        if f"{base}@raw" in keys:
            plan.append((base, f"{base}@raw", COMPARE_KEYS))
        if "interpolation" in keys:
            plan.append((base, "interpolation", (*records.INBETWEEN_KEYS, "jerk")))
        if "real" in keys:
            plan.append((base, "real", ("fid", "kid", "diversity", "r_precision_top3", *REALISM_COMPARE)))
    found = [c for a, b, names in plan for name in names if (c := agg.comparison(a, b, name)) is not None]
    return [c.to_dict() for c in stats.holm(found, margins)]


def _jsonable(obj: Any) -> Any:
    import json

    try:
        json.dumps(obj)
        return obj
    except TypeError:
        return json.loads(json.dumps(obj, default=str))


# --- the run -----------------------------------------------------------------------------------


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
    work_dir: str | os.PathLike[str] | None = None,
    ranks: Ranks | None = None,
    margins: dict[str, Any] | None = None,
) -> dict[str, Any] | None:
    """Run the evaluation; returns the results on rank 0 (``None`` on the others). With
    ``work_dir`` finished shards are kept there and reused by a rerun of the same settings."""
    from ikmo.eval.evaluator import find_evaluator
    from ikmo.eval.margins import load_margins, margin_values
    from ikmo.finish import features_for_joints

    ranks = ranks or Ranks()
    t_start = time.time()
    model_path, pipes, data_path, ds = open_model_and_data(model, data, protocol.seed, device)
    skel = ds.skeleton
    fp = dataset_fingerprint(data_path)
    ev = evaluator or find_evaluator(data_path, evaluator_path, glove_dir=glove_dir)
    if ev.cfg.feature_dim != skel.feature_dim:
        raise CheckpointError(
            f"evaluator {ev.source} reads {ev.cfg.feature_dim}-dim features, but {data_path} holds {skel.feature_dim}-dim ones"
        )
    notes: list[str] = []
    if not (np.allclose(pipes.main.mean.numpy(), ds.mean) and np.allclose(pipes.main.std.numpy(), ds.std)):
        notes.append(f"the model's feature statistics differ from {data_path}'s Mean/Std: it was trained on other data")
    if ev.kind == "t2m":
        notes.append("the original T2M evaluator (GloVe) was used: numbers are on the published scale if the data is HumanML3D")
    else:
        notes.append("our evaluator (trained on this dataset, our text encoder instead of GloVe): numbers are comparable "
                     "between the rows of this run, not with published HumanML3D numbers")

    needing = [m.key for m in methods if m.use_controlnet]
    if pipes.main.controlnet is None and needing:
        # A base alone runs the rows without a ControlNet (text + Motion Optimization): how a new
        # base compares before a ControlNet is trained on it.
        raise CheckpointError(f"{model_path}: a base model without a Motion ControlNet; {', '.join(needing)} need one "
                              "(ikmo train control), or evaluate the base alone with --ablation no-controlnet")
    runnable, skipped = [], []
    for m in methods:
        why = pipes.missing(m)
        if why is None:
            runnable.append(m)
        else:
            skipped.append({"method": m.key, "label": m.label, "reason": why})
            log(f"skipping {m.key}: {why}")

    ref_emb, ref_cache = reference_embeddings(ev, data_path, fp, protocol.seed + 7777, progress and ranks.is_main)
    ref = stats.Reference(ref_emb)
    infos = item_infos(data_path, ds.ids, [ds.captions(i) for i in range(len(ds))])
    items = select_items(infos, protocol)
    n = len(items)
    if n < 2:
        raise DataError(f"{data_path}: the test split has {n} usable motion(s); evaluation needs at least 2")
    keys = [infos[i].content for i in items]
    sources = [infos[i].source for i in items]
    seeds = [prepare_seed(ds, items, protocol, s) for s in range(protocol.seeds)]

    # The weights are checked per shard (``weights_id``), each method against the files it reads,
    # so retraining one variant or editing the model card keeps the other methods' shards.
    ident = identity({"model": str(model_path.resolve()), "model_config": pipes.main.model_cfg.to_dict(), "data": fp,
                      "evaluator": ev.identity, "protocol": protocol.to_dict(), "items": items, "code": code_fingerprint()})
    store = ShardStore(Path(work_dir) if work_dir is not None else None, ident)
    shards = plan_shards(runnable, protocol, n)
    mm_methods = [m for m in runnable if m.key in protocol.mm_methods and protocol.mm_motions > 0]
    mm_n = min(protocol.mm_motions, n)
    todo = [(k, sh) for k, sh in enumerate(shards) if ranks.mine(k)]
    mm_todo = [(len(shards) + k, m) for k, m in enumerate(mm_methods) if ranks.mine(len(shards) + k)]
    total = sum(len(sh[3]) for _, sh in todo) + len(mm_todo) * mm_n * protocol.mm_repeats
    bar = tqdm(total=total, desc=f"eval{f' rank {ranks.rank}' if ranks.world > 1 else ''}", unit="motion",
               disable=not progress, dynamic_ncols=True)
    resumed, resumed_seconds = 0, 0.0
    weights = {v: identity(_weights_stamp(model_path, v)) for v in {m.variant for m in runnable}}
    produced: dict[str, dict[str, np.ndarray]] = {}
    seconds: dict[str, float] = {m.key: 0.0 for m in runnable}
    work = [(name, m, lambda m=m, s=s, jobs=jobs: generate_shard(pipes.get(m.variant), m, ev, seeds[s], jobs, protocol, skel), len(jobs))
            for _, (name, m, s, jobs) in todo]
    work += [(f"{m.key}-{identity(m.to_dict())[:8]}-mm", m,
              lambda m=m: multimodality_shard(pipes.get(m.variant), m, ev, seeds[0], protocol, mm_n), mm_n * protocol.mm_repeats)
             for _, m in mm_todo]
    for name, m, make, size in work:
        bar.set_postfix_str(name.rsplit("-", 1)[0])
        got = store.load(name)
        if got is not None and str(got.get("weights_id", "")) != weights[m.variant]:
            got = None  # made with other weights of this method: a retrained model or variant
        if got is None:
            t0 = time.time()
            got = make()
            got["seconds"] = np.float64(time.time() - t0)  # what the shard cost, kept for a resumed run's timing
            got["weights_id"] = np.array(weights[m.variant])
            store.save(name, got)
        else:
            resumed += 1
            resumed_seconds += float(got.get("seconds", np.nan))
        seconds[m.key] += float(got.get("seconds", np.nan))
        produced[name] = got
        bar.update(size)
    bar.close()
    gathered = gather((produced, seconds, resumed, resumed_seconds), ranks)
    if not ranks.is_main:
        return None
    for other, secs, res, res_s in gathered[1:]:
        produced.update(other)
        resumed += res
        resumed_seconds += res_s
        for k, v in secs.items():
            seconds[k] += v
    if resumed:
        log(f"resumed: {resumed} finished shard(s) reused from {store.dir}")

    # Rows: real, interpolation, every method's finished and raw output.
    L, S = len(protocol.levels), protocol.seeds
    t_measure = time.time()
    text_emb, shuffled_text = [], []
    real_emb = np.zeros((S, L, n, ref_emb.shape[1]))
    interp_emb = np.zeros_like(real_emb)
    real_vals: dict[str, np.ndarray] = {}
    interp_vals: dict[str, np.ndarray] = {}
    for s, sd in enumerate(seeds):
        sample = sd.sample
        text_emb.append(ev.embed_texts(sample.tokens))
        perm = stats.shuffled_pairs(n, keys, np.random.default_rng([protocol.seed, s, 5]))
        shuffled_text.append(text_emb[-1][perm])
        emb = ev.embed_motions(sample.features, sample.lengths)
        for li in range(L):
            truth = sd.plain[li].truth
            real_emb[s, li] = emb
            for k, v in records.measure(sample.joints, sample.joints, sample.lengths, truth, skel).items():
                real_vals.setdefault(k, np.full((S, L, n), np.nan))[s, li] = v
            interp = records.interpolation(sample.joints, sample.lengths, truth, skel)
            feats = [features_for_joints(interp[i, :ln], sample.features[i], skel) for i, ln in enumerate(sample.lengths)]
            interp_emb[s, li] = ev.embed_motions(feats, sample.lengths)
            for k, v in records.measure(interp, sample.joints, sample.lengths, truth, skel).items():
                interp_vals.setdefault(k, np.full((S, L, n), np.nan))[s, li] = v
    rows = [RowData(REAL, "-", real_emb, real_vals), RowData(INTERPOLATION, "-", interp_emb, interp_vals)]
    for m in runnable:
        for stage in ("finished", "raw"):
            emb = np.zeros((S, L, n, ref_emb.shape[1]))
            vals: dict[str, np.ndarray] = {}
            for name, _, s, jobs in (sh for sh in shards if sh[1].key == m.key):
                got = produced[name]
                li_arr = np.array([li for li, _ in jobs])
                pos = np.array([i for _, i in jobs])
                emb[s, li_arr, pos] = got[f"{stage}.emb"]
                for k in records.PER_MOTION_KEYS:
                    vals.setdefault(k, np.full((S, L, n), np.nan))[s, li_arr, pos] = got[f"{stage}.m.{k}"]
            mm = float("nan")
            mm_name = f"{m.key}-{identity(m.to_dict())[:8]}-mm"
            if stage == "finished" and mm_name in produced:
                mm = M.multimodality(produced[mm_name]["mm.emb"], np.random.default_rng([protocol.seed, 99]), protocol.mm_pairs)
            rows.append(RowData(m, stage, emb, vals, mm))

    agg = Aggregator(protocol, ref, text_emb, keys, n, sources)
    out_rows = [r for row in rows for r in agg.summarise(row)]
    sanity = _sanity(agg, rows[0], shuffled_text, protocol)
    margin_doc = margins if margins is not None else load_margins(ev.identity, fp, protocol, log=lambda m: notes.append(m))
    margins_used = margin_values(margin_doc)
    comps = comparisons(agg, rows, margins_used)
    per_source = {row.key: agg.per_source(row, records.PER_MOTION_KEYS) for row in rows if row.stage != "raw"}
    measure_seconds = time.time() - t_measure
    name = "default" if model is None else model_path.name
    return {
        "format": "ikmo-eval-results",
        "version": 2,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "model": {"name": name, "path": str(model_path), "variants": pipes.variants, "meta": _jsonable(pipes.main.meta),
                  "model_config": pipes.main.model_cfg.to_dict()},
        "data": {**fp, "split": "test", "test_items": len(ds), "evaluated_items": n, "items": items,
                 "ids": seeds[0].sample.ids, "sources": {s: sources.count(s) for s in sorted(set(sources))},
                 "takes": len({infos[i].take for i in items}), "contents": len(set(keys))},
        "evaluator": {"kind": ev.kind, "source": ev.source, "identity": ev.identity, "config": ev.cfg.to_dict(),
                      "trained_on": ev.dataset, "meta": _jsonable(ev.meta)},
        "reference": {"count": int(ref_emb.shape[0]), "cache": ref_cache},
        "protocol": protocol.to_dict(),
        "methods": [m.to_dict() for m in runnable],
        "skipped": skipped,
        "control_targets": CONTROL_TARGETS,
        "notes": notes,
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "torch_threads": torch.get_num_threads(), "device": device, "ranks": ranks.world},
        "timing": {"total_seconds": round(time.time() - t_start, 1), "measure_seconds": round(measure_seconds, 1),
                   "torch_threads": torch.get_num_threads(), "resumed_shards": resumed,
                   # This run's time plus what its reused shards cost when they were made: the
                   # time of an uninterrupted run (NaN when a reused shard did not record it).
                   "uninterrupted_seconds": round(time.time() - t_start + resumed_seconds, 1),
                   "resumed_seconds": round(resumed_seconds, 3),
                   "per_method": {k: {"generation_seconds": round(v, 1)} for k, v in seconds.items()}},
        "rows": out_rows,
        "sanity": sanity,
        "comparisons": comps,
        "margins": {"source": (margin_doc or {}).get("_path"), "metrics": margins_used},
        "per_source": per_source,
        # Each pair's text-match values too (its R-precision hits and matching distance over the
        # same batches in every run of this protocol), so `ikmo eval compare` pairs them.
        "_per_motion": {row.key: {"emb": row.emb.astype(np.float32), **row.values, **agg.match(row)} for row in rows},
    }


def _weights_stamp(path: Path, variant: str | None = None) -> list[tuple[str, str]]:
    """Names and content hashes of the files a method's weights come from (a retrained model is
    new): the checkpoint's own files but its Markdown, and for a variant that variant's folder;
    the other variants and the model card are not part of it. Contents, not modification times:
    a fresh clone, or `ikmo train assemble --keep-variants` writing the same bytes again, keeps
    the shards."""
    files = [p for p in path.iterdir() if p.is_file() and p.suffix != ".md"]
    if variant is not None:
        files += [p for p in (path / "variants" / variant).rglob("*") if p.is_file()]
    return sorted((str(p.relative_to(path)), file_sha256(p)) for p in files)


def _sanity(agg: Aggregator, real: RowData, shuffled_text: list[np.ndarray], protocol: EvalProtocol) -> dict[str, Any]:
    """R-precision of real motions with their own captions and with shuffled ones, and chance."""
    own = agg.match(real)
    shuf = agg.match(real, shuffled_text)
    size = min(protocol.r_precision_batch, real.emb.shape[2])
    out: dict[str, Any] = {"batch_size": size, "batches_per_level": len(agg.batches[0][0])}
    for k in (1, 2, 3):
        key = f"r_precision_top{k}"
        out[key] = {"real": stats.per_motion_estimate(own[key]), "shuffled": stats.per_motion_estimate(shuf[key]),
                    "chance": min(1.0, k / size)}
    return out


CONTROL_TARGETS = (
    "Traj.err/Loc.err/Avg.err count the pelvis at trajectory frames (target: the trajectory point) and every joint "
    "at keyframes (target: the real pose placed by Align: onto the trajectory point, else onto the generated pelvis "
    "x/z); Pose Dist is pelvis-centred at keyframes; targets are the unrotated real motion"
)
