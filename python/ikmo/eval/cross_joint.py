"""OmniControl's cross-joint protocol: how well a single joint (or a random pair) follows a
path taken from a real test motion, at five sparsity levels, and how real the motion stays.

For each setting (pelvis, left/right foot, head, left/right wrist, a random pair of joints per
motion) and each level (1, 2, 5 frames, 25 %, 100 %), every evaluated motion gets its caption
and the real positions of the setting's joints at that many frames drawn at random (the same
frames for both joints of a pair). The pelvis goes in as the trajectory (what the ControlNet's
trajectory encoder reads); any other joint as a world-frame joint path (``Controls.world_path``,
met by Motion Optimization). No keyframe poses are given: the text decides the rest.

Measured on the finished motion (what a user receives), OmniControl's formulas over the
controlled joint-frames: Traj.err (share of motions with a miss over 50 cm), Loc.err (share of
joint-frames over 50 cm), Avg.err (mean distance, m); realism beside them: FID and R-precision
(our evaluator), foot skating, jerk and foot penetration, with the real motions' values as the
noise floor. Intervals: 95 % bootstrap over the motions (FID: half-samples), each setting's
value the mean over the five levels.

Frames, captions and noise come from generators seeded by ``(seed, setting, level, item)``, so
a rerun gives the same numbers and finished shards are reused (``--out`` keeps them).
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from ikmo import kinematics
from ikmo.control import SPARSITY_LEVELS, Controls, frames_for_level
from ikmo.errors import DataError
from ikmo.eval import records, stats
from ikmo.eval.protocol import OURS, EvalProtocol
from ikmo.eval.shards import ShardStore, code_fingerprint, identity
from ikmo.skeleton import Skeleton

#: The settings of OmniControl's cross-joint table: one joint each, and a random pair.
SETTINGS: tuple[str, ...] = ("pelvis", "left_foot", "right_foot", "head", "left_wrist", "right_wrist", "random_pair")
RANDOM_PAIR = "random_pair"
CONTROL_KEYS = ("traj_err_50", "loc_err_50", "avg_err")
REALISM_KEYS = ("skating_ratio", "jerk", "foot_penetration")
MATCH_KEY = "r_precision_top3"


@dataclass(frozen=True)
class CrossJointProtocol:
    """Settings of a cross-joint run (defaults: ≈ 25 minutes on 2 CPU cores)."""

    motions: int = 32  # test motions, stratified by source, one per take
    levels: tuple[str, ...] = SPARSITY_LEVELS
    settings: tuple[str, ...] = SETTINGS
    steps: int = 10  # sampling steps, with the Motion Optimization schedule of `ikmo generate`
    batch_size: int = 32
    r_precision_batch: int = 32
    bootstrap: int = 1000
    bootstrap_sets: int = 200
    seed: int = 0

    def generation(self) -> EvalProtocol:
        """How the motions are sampled: ``ikmo generate``'s default schedule at ``steps`` steps."""
        return EvalProtocol(name="cross-joint", steps=self.steps)

    def __post_init__(self) -> None:
        unknown = [s for s in self.settings if s not in SETTINGS]
        if unknown:
            raise ValueError(f"settings: unknown {unknown}; choose from {list(SETTINGS)}")
        if self.motions < 2:
            raise ValueError(f"motions: need at least 2, got {self.motions}")
        for level in self.levels:
            frames_for_level(level, 196)

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "levels": list(self.levels), "settings": list(self.settings)}


def setting_joints(setting: str, skeleton: Skeleton, rng: np.random.Generator) -> list[int]:
    """The joint indices a motion controls under ``setting`` (a pair is drawn from ``rng``)."""
    if setting == RANDOM_PAIR:
        return sorted(int(j) for j in rng.choice(skeleton.n_joints, size=2, replace=False))
    return [skeleton.joint_names.index(setting)]


def joint_controls(real: np.ndarray, lengths: list[int], joints: list[list[int]], level: str,
                   rngs: list[np.random.Generator]) -> tuple[Controls, np.ndarray]:
    """Controls for real joints ``[B, T, J, 3]`` with motion ``i``'s ``joints[i]`` at the
    level's random frames, and the controlled mask ``[B, T, J]`` (targets: ``real``)."""
    b, t, j = real.shape[:3]
    mask = np.zeros((b, t, j), dtype=bool)
    for i, n in enumerate(lengths):
        frames = rngs[i].permutation(n)[: frames_for_level(level, n)]
        mask[i, frames[:, None], joints[i]] = True
    target = torch.as_tensor(real * mask[..., None], dtype=torch.float32)
    traj_mask = torch.as_tensor(mask[:, :, 0])
    path_mask = torch.as_tensor(mask).clone()
    path_mask[:, :, 0] = False  # the pelvis is the trajectory
    controls = Controls(target[:, :, 0].clone(), traj_mask, torch.zeros_like(target), torch.zeros(b, t, dtype=torch.bool),
                        world_path=target, world_path_mask=path_mask)
    return controls, mask


def generate_cell(pipe, ev, sample, setting: str, level: str, protocol: CrossJointProtocol, skeleton: Skeleton) -> dict[str, np.ndarray]:
    """Generate and measure every motion of one setting and level."""
    from ikmo.eval.runner import generation_options, seed_of

    n = sample.size
    rngs = [np.random.default_rng(seed_of(protocol.seed, setting, level, "frames", item)) for item in sample.items]
    joints = [setting_joints(setting, skeleton, r) for r in rngs]
    controls, mask = joint_controls(sample.joints, sample.lengths, joints, level, rngs)
    seeds = [seed_of(protocol.seed, setting, level, "noise", item) for item in sample.items]
    options = generation_options(OURS, protocol.generation(), seeds)
    gen = pipe.generate(sample.captions, sample.lengths, controls, options)
    out_joints = np.zeros_like(sample.joints)
    for i, ln in enumerate(sample.lengths):
        out_joints[i, :ln] = gen.joints[i, :ln]
    rows = np.asarray(kinematics.control_errors(out_joints, sample.joints * mask[..., None], mask, skeleton=skeleton), dtype=np.float64)
    rows = rows.reshape(n, 5)
    out = {"traj_err_50": rows[:, 1], "loc_err_50": rows[:, 3], "avg_err": rows[:, 4],
           "joints": np.array([j + [-1] * (2 - len(j)) for j in joints], dtype=np.int64),
           "emb": ev.embed_motions([gen.features[i, :ln] for i, ln in enumerate(sample.lengths)], sample.lengths)}
    out["skating_ratio"] = np.asarray(kinematics.skating_ratio(out_joints, np.asarray(sample.lengths), skeleton=skeleton),
                                      dtype=np.float64).reshape(n)
    body = records.body_realism(out_joints, sample.lengths, skeleton)
    out["jerk"], out["foot_penetration"] = body["jerk"], body["foot_penetration"]
    return out


def _summary(values: np.ndarray, idx: np.ndarray) -> dict[str, float]:
    """Mean over levels and motions of ``values [L, n]`` and its 95 % bootstrap interval."""
    v = values[None]
    reps = stats.per_motion_replicates(v, idx)
    reps = reps[np.isfinite(reps)]
    lo, hi = np.percentile(reps, [2.5, 97.5]) if reps.size >= 10 else (np.nan, np.nan)
    return {"mean": stats.per_motion_estimate(v), "lo": float(lo), "hi": float(hi), "ci95": float((hi - lo) / 2)}


def _distribution_summary(emb: np.ndarray, ref: stats.Reference, sets: np.ndarray) -> dict[str, float]:
    """FID of ``emb [L, n, dim]`` (mean over levels) and ± 1.96 sd over half-samples."""
    mean = float(np.mean([ref.fid(e) for e in emb]))
    reps = np.array([np.mean([ref.fid(e[s]) for e in emb]) for s in sets])
    ci = 1.96 * float(reps.std(ddof=1))
    return {"mean": mean, "lo": mean - ci, "hi": mean + ci, "ci95": ci}


def _r_precision(ev, text_emb: np.ndarray, emb: np.ndarray, batches: list[list[int]], idx: np.ndarray) -> dict[str, float]:
    hits = np.stack([stats.match_values(text_emb, e, batches)[MATCH_KEY] for e in emb])  # [L, n]
    return _summary(hits, idx)


def evaluate_cross_joint(model: str | os.PathLike[str] | None, data: str | os.PathLike[str] | None,
                         protocol: CrossJointProtocol, *, work_dir: Path | None = None, progress: bool = True,
                         evaluator_path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Run the protocol; returns ``results`` (``rows``: one per setting, plus ``real``)."""
    from ikmo.eval.evaluator import dataset_fingerprint, find_evaluator
    from ikmo.eval.runner import (
        _weights_stamp,
        draw_sample,
        open_model_and_data,
        reference_embeddings,
        seed_of,
        select_items,
    )
    from ikmo.eval.selection import item_infos

    t_start = time.time()
    model_path, pipes, data_path, ds = open_model_and_data(model, data, protocol.seed)
    skel = ds.skeleton
    fp = dataset_fingerprint(data_path)
    ev = find_evaluator(data_path, evaluator_path)
    infos = item_infos(data_path, ds.ids, [ds.captions(i) for i in range(len(ds))])
    items = select_items(infos, EvalProtocol(motions=protocol.motions, seed=protocol.seed))
    if len(items) < 2:
        raise DataError(f"{data_path}: the test split has {len(items)} usable motion(s); the protocol needs at least 2")
    sample = draw_sample(ds, items, seed_of(protocol.seed, "cross-joint", "window"))
    ref_emb, _ = reference_embeddings(ev, data_path, fp, protocol.seed + 7777, progress)
    ref = stats.Reference(ref_emb)
    ident = identity({"model": str(model_path.resolve()), "weights": _weights_stamp(model_path), "data": fp,
                      "evaluator": ev.identity, "protocol": protocol.to_dict(), "items": items, "kind": "cross-joint",
                      "generation": protocol.generation().to_dict(), "code": code_fingerprint()})  # a changed default schedule or build reuses no shard
    store = ShardStore(work_dir, ident)
    pipe = pipes.get(None)
    cells = [(s, lv) for s in protocol.settings for lv in protocol.levels]
    got: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    with tqdm(total=len(cells) * sample.size, desc="cross-joint", unit="motion", disable=not progress, dynamic_ncols=True) as bar:
        for setting, level in cells:
            name = f"{setting}-{level.replace('%', 'pct')}"
            bar.set_postfix_str(name)
            cell = store.load(name)
            if cell is None:
                cell = generate_cell(pipe, ev, sample, setting, level, protocol, skel)
                store.save(name, cell)
            got[(setting, level)] = cell
            bar.update(sample.size)

    n = sample.size
    idx = stats.bootstrap_indices(n, protocol.bootstrap, protocol.seed)
    sets = stats.half_samples(n, protocol.bootstrap_sets, protocol.seed)
    keys = [infos[i].content for i in items]
    batches = stats.r_precision_batches(keys, [protocol.seed, 7], protocol.r_precision_batch)
    text_emb = ev.embed_texts(sample.tokens)
    real_emb = ev.embed_motions(sample.features, sample.lengths)
    rows = []
    real_body = records.body_realism(sample.joints, sample.lengths, skel)
    real_vals = {"skating_ratio": np.asarray(kinematics.skating_ratio(sample.joints, np.asarray(sample.lengths), skeleton=skel),
                                             dtype=np.float64).reshape(n),
                 "jerk": real_body["jerk"], "foot_penetration": real_body["foot_penetration"]}
    rows.append({"setting": "real", "levels": {},
                 "metrics": {"fid": _distribution_summary(real_emb[None], ref, sets),
                             MATCH_KEY: _r_precision(ev, text_emb, real_emb[None], batches, idx),
                             **{k: _summary(v[None], idx) for k, v in real_vals.items()}}})
    for setting in protocol.settings:
        cells_of = [got[(setting, lv)] for lv in protocol.levels]
        stack = {k: np.stack([c[k] for c in cells_of]) for k in (*CONTROL_KEYS, *REALISM_KEYS)}
        emb = np.stack([c["emb"] for c in cells_of])
        metrics = {k: _summary(v, idx) for k, v in stack.items()}
        metrics["fid"] = _distribution_summary(emb, ref, sets)
        metrics[MATCH_KEY] = _r_precision(ev, text_emb, emb, batches, idx)
        per_level = {lv: {k: _summary(stack[k][li : li + 1], idx) for k in CONTROL_KEYS} for li, lv in enumerate(protocol.levels)}
        pairs = sorted({tuple(int(x) for x in j) for c in cells_of for j in c["joints"]})
        rows.append({"setting": setting, "metrics": metrics, "levels": per_level,
                     "joints": [[skel.joint_names[x] for x in p if x >= 0] for p in pairs][:10]})
    return {"format": "ikmo-cross-joint-results", "version": 1, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "model": str(model_path), "data": {**fp, "evaluated_items": n, "items": items},
            "evaluator": {"kind": ev.kind, "identity": ev.identity}, "protocol": protocol.to_dict(),
            "machine": {"cpus": os.cpu_count(), "torch_threads": torch.get_num_threads()},
            "timing": {"total_seconds": round(time.time() - t_start, 1)}, "rows": rows}


# --- the report ----------------------------------------------------------------------------------

LABELS = {"real": "Real", "pelvis": "Pelvis", "left_foot": "Left foot", "right_foot": "Right foot", "head": "Head",
          "left_wrist": "Left wrist", "right_wrist": "Right wrist", RANDOM_PAIR: "Random pair"}
COLUMNS = (("fid", "FID ↓", 3), (MATCH_KEY, "R-precision (Top-3) ↑", 3), ("skating_ratio", "Foot skating ratio ↓", 4),
           ("jerk", "Jerk (m/frame³) →", 4), ("foot_penetration", "Foot penetration (m) ↓", 4),
           ("traj_err_50", "Traj.err. (50 cm) ↓", 3), ("loc_err_50", "Loc.err. (50 cm) ↓", 4), ("avg_err", "Avg.err. (m) ↓", 4))


def _cell(m: dict[str, float] | None, digits: int) -> str:
    if m is None or not np.isfinite(m.get("mean", np.nan)):
        return "–"
    ci = m.get("ci95", np.nan)
    return f"{m['mean']:.{digits}f}" + (f" ± {ci:.{digits}f}" if np.isfinite(ci) else "")


def markdown(res: dict[str, Any]) -> str:
    """The cross-joint tables: each setting over the five levels, and Avg.err per level."""
    p, d = res["protocol"], res["data"]
    lines = [f"Finished motions of `{Path(res['model']).name}` on {d['evaluated_items']} held-out test motions × "
             f"{len(p['levels'])} levels ({', '.join(p['levels'])}), {p['steps']} sampling steps, text + the controlled "
             f"joint(s) only (no keyframes), made {res['created'][:10]} with `ikmo eval cross-joint` "
             f"({res['timing']['total_seconds'] / 60:.0f} min, {res['machine']['cpus']}-core CPU). Mean over the levels; "
             "± half the 95 % bootstrap interval over the motions (FID: 1.96 sd over half-samples).", "",
             "| Controlled joint | " + " | ".join(c[1] for c in COLUMNS) + " |", "|---|" + "|".join([":---:"] * len(COLUMNS)) + "|"]
    for row in res["rows"]:
        cells = [_cell(row["metrics"].get(k), dg) if not (row["setting"] == "real" and k in CONTROL_KEYS) else "–"
                 for k, _, dg in COLUMNS]
        lines.append(f"| {LABELS.get(row['setting'], row['setting'])} | " + " | ".join(cells) + " |")
    lines += ["", "Avg.err. (m) per level:", "", "| Controlled joint | " + " | ".join(p["levels"]) + " |",
              "|---|" + "|".join([":---:"] * len(p["levels"])) + "|"]
    for row in res["rows"]:
        if row["setting"] == "real":
            continue
        lines.append(f"| {LABELS.get(row['setting'], row['setting'])} | "
                     + " | ".join(_cell(row["levels"][lv]["avg_err"], 4) for lv in p["levels"]) + " |")
    return "\n".join(lines) + "\n"
