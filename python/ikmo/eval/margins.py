"""The noise floor of the default protocol, and the margins file built from it.

Two sources of noise decide how small a difference the protocol can see:

* **Real vs real.** The test split's takes are cut at random into two halves; each half draws
  the default protocol's sample (``motions`` items, stratified, one per take) and is measured
  as a method would be: FID and KID against the reference, diversity, R-precision over
  distinct-content batches, and the realism metrics a real motion has. The spread of the
  halves' difference over many cuts is what two equally good methods on *different* motions
  would show. The FID and KID between the two halves themselves are recorded too.
* **Seed to seed.** From a default run with several seeds: the spread of each metric's per-seed
  value. Two runs of one model differing only in their seeds differ by about
  ``1.96 · sd · √(2 / seeds)``.

A metric's margin is the larger of the two where both exist: the smallest difference the
default protocol can tell from noise. ``ikmo eval margins`` writes ``margins.json`` beside this
module; the report calls a difference a finding only when it clears both the paired test and
the margin.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from ikmo.eval import stats
from ikmo.eval.evaluator import Evaluator, dataset_fingerprint, fingerprint_key
from ikmo.eval.protocol import EvalProtocol
from ikmo.eval.selection import item_infos, stratified_items
from ikmo.utils.atomic import write_text_atomic

MARGINS_FILE = Path(__file__).with_name("margins.json")
#: Real-motion metrics measured on both halves (per motion, then averaged).
REAL_KEYS = ("jerk", "foot_penetration", "foot_float", "feet_below_floor", "bone_cv", "skating_ratio")
SET_KEYS = ("fid", "kid", "diversity", "r_precision_top1", "r_precision_top3", "matching_score")


def _real_metrics(joints: np.ndarray, lengths: list[int], skeleton) -> dict[str, float]:
    from ikmo import kinematics
    from ikmo.eval.records import body_realism

    per = {k: float(np.mean(v)) for k, v in body_realism(joints, lengths, skeleton).items()}
    per["skating_ratio"] = float(np.mean(kinematics.skating_ratio(joints, np.asarray(lengths), skeleton=skeleton)))
    return per


def real_vs_real(ev: Evaluator, data: Path, protocol: EvalProtocol, splits: int, ref: stats.Reference,
                 progress: bool = True, draws: int = 4) -> dict[str, Any]:
    """Differences between two take-disjoint halves of the test split over ``splits`` random
    cuts: ``{metric: [splits] differences}``, plus the halves' own FID and KID."""
    from ikmo.data.dataset import MotionDataset
    from ikmo.eval.runner import draw_sample

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = MotionDataset(data, "test", seed=protocol.seed, warn=False)
    infos = item_infos(data, ds.ids, [ds.captions(i) for i in range(len(ds))])
    everything = list(range(len(ds)))
    # A few draws of every item's caption and window, embedded once; split r uses draw r % draws.
    drawn = []
    for d in tqdm(range(draws), desc="embed real test motions", disable=not progress, leave=False):
        sample = draw_sample(ds, everything, seed=9000 + d)
        drawn.append((sample, ev.embed_motions(sample.features, sample.lengths), ev.embed_texts(sample.tokens)))
    takes = sorted({i.take for i in infos})
    n = protocol.motions or len(ds) // 2
    diffs: dict[str, list[float]] = {k: [] for k in (*SET_KEYS, *REAL_KEYS)}
    between: dict[str, list[float]] = {"fid": [], "kid": []}
    rng = np.random.default_rng([protocol.seed, 2024])
    for r in tqdm(range(splits), desc="real vs real", disable=not progress, leave=False):
        sample, memb, temb = drawn[r % draws]
        half = set(np.asarray(takes)[rng.permutation(len(takes))[: len(takes) // 2]].tolist())
        values = []
        for side in (True, False):
            pool = [i for i in everything if (infos[i].take in half) == side]
            picked = [pool[k] for k in stratified_items([infos[i] for i in pool], n, int(rng.integers(1 << 30)))]
            emb, txt = memb[picked], temb[picked]
            keys = [infos[i].content for i in picked]
            batches = stats.r_precision_batches(keys, [r, int(side)], protocol.r_precision_batch)
            match = stats.match_values(txt, emb, batches)
            v = stats.distribution(emb, ref, protocol.diversity_pairs, [r, int(side)])
            v.update({k: float(np.nanmean(match[k])) for k in ("r_precision_top1", "r_precision_top3", "matching_score")})
            joints = sample.joints[picked]
            v.update(_real_metrics(joints, [sample.lengths[i] for i in picked], ds.skeleton))
            values.append((v, emb))
        (a, ea), (b, eb) = values
        for k in diffs:
            diffs[k].append(a[k] - b[k])
        between["fid"].append(stats.Reference(eb).fid(ea))
        between["kid"].append(stats.kid(ea, eb))
    return {"differences": diffs, "between_halves": between, "motions_per_half": n, "takes": len(takes)}


def seed_spread(results: dict[str, Any], row: str = "ours") -> dict[str, dict[str, float]]:
    """Per metric: the standard deviation of the per-seed values of ``row`` (mean over levels)
    and the margin it implies for two runs that differ only in their seeds."""
    out = {}
    for r in results["rows"]:
        if r["method"] != row or r["level"] != "mean":
            continue
        for name, m in r["metrics"].items():
            vals = np.asarray([v for v in m.get("values", []) if v is not None and math.isfinite(v)], dtype=np.float64)
            if vals.size >= 2:
                sd = float(vals.std(ddof=1))
                out[name] = {"sd": sd, "seeds": int(vals.size), "margin": 1.96 * sd * math.sqrt(2 / vals.size)}
    return out


def build(ev: Evaluator, data: Path, protocol: EvalProtocol, splits: int, results: dict[str, Any] | None,
          ref: stats.Reference, progress: bool = True) -> dict[str, Any]:
    rvr = real_vs_real(ev, data, protocol, splits, ref, progress)
    spread = seed_spread(results) if results is not None else {}
    metrics: dict[str, dict[str, Any]] = {}
    for name in sorted(set(rvr["differences"]) | set(spread)):
        entry: dict[str, Any] = {}
        cands = []
        if name in rvr["differences"]:
            d = np.abs(np.asarray(rvr["differences"][name]))
            entry["real_vs_real"] = {"p95_abs_difference": float(np.percentile(d, 95)), "mean_abs_difference": float(d.mean())}
            cands.append(("real vs real", entry["real_vs_real"]["p95_abs_difference"]))
        if name in spread:
            entry["seeds"] = spread[name]
            cands.append(("seeds", spread[name]["margin"]))
        source, value = max(cands, key=lambda c: c[1])
        entry.update({"margin": float(value), "from": source})
        metrics[name] = entry
    fp = dataset_fingerprint(data)
    return {
        "format": "ikmo-eval-margins",
        "version": 1,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "evaluator": ev.identity,
        "data": {"name": fp.get("name"), "key": fingerprint_key(fp)},
        "protocol": {"name": protocol.name, "motions": protocol.motions, "seeds": protocol.seeds, "levels": list(protocol.levels)},
        "splits": splits,
        "motions_per_half": rvr["motions_per_half"],
        "real_vs_real": {k: {"mean": float(np.mean(v)), "sd": float(np.std(v))} for k, v in rvr["between_halves"].items()},
        "seed_spread_from": None if results is None else results.get("_path"),
        "metrics": metrics,
    }


def merged(existing: dict[str, Any], doc: dict[str, Any], only: list[str]) -> dict[str, Any]:
    """``existing`` with the ``only`` metrics' entries taken from a new measurement ``doc`` and
    everything else kept as it was: a metric added to the protocol gets its margin without the
    others' changing (each new entry says when and from which run it was measured)."""
    for key in ("evaluator", "data", "protocol"):
        if existing.get(key) != doc.get(key):
            raise ValueError(f"margins: the existing file was made with {key} {existing.get(key)!r}, this measurement "
                             f"with {doc.get(key)!r}; measure every metric again (without --only)")
    unknown = sorted(set(only) - set(doc["metrics"]))
    if unknown:
        raise ValueError(f"--only: no margin measured for {unknown} (measured: {sorted(doc['metrics'])})")
    out = {**existing, "metrics": dict(existing.get("metrics", {}))}
    for name in only:
        out["metrics"][name] = {**doc["metrics"][name], "added": doc["created"], "seeds_from": doc["seed_spread_from"]}
    out["metrics"] = dict(sorted(out["metrics"].items()))
    return out


def write(doc: dict[str, Any], path: Path = MARGINS_FILE) -> Path:
    write_text_atomic(path, json.dumps(doc, indent=1) + "\n")
    return path


def load_margins(evaluator_identity: str, fp: dict[str, Any], protocol: EvalProtocol, path: Path = MARGINS_FILE,
                 log=print) -> dict[str, Any] | None:
    """The committed margins if they were made for this evaluator and data (else ``None``,
    with a note); a protocol other than the default gets them with a note that its own noise
    is larger or smaller."""
    if not path.is_file():
        log(f"no margins file ({path}); differences are judged by the paired test alone (run `ikmo eval margins`)")
        return None
    doc = json.loads(path.read_text(encoding="utf-8"))
    if doc.get("evaluator") != evaluator_identity or doc.get("data", {}).get("key") != fingerprint_key(fp):
        log(f"the margins in {path} were made for another evaluator or dataset; differences are judged by the paired test alone")
        return None
    made = doc.get("protocol", {})
    if (made.get("motions"), made.get("seeds")) != (protocol.motions, protocol.seeds):
        log(f"margins were measured for the default protocol ({made.get('motions')} motions, {made.get('seeds')} seeds); "
            f"this run uses {protocol.motions or 'all'} motions and {protocol.seeds} seed(s)")
    doc["_path"] = str(path)
    return doc


def margin_values(doc: dict[str, Any] | None) -> dict[str, float]:
    """``{metric: margin}`` of a margins file's content (empty for none)."""
    return {k: v["margin"] for k, v in (doc or {}).get("metrics", {}).items()}


def committed_margins(path: Path = MARGINS_FILE) -> dict[str, float]:
    """The committed file's margins, whatever evaluator made them (``ikmo eval compare``: two runs
    of one evaluator are compared, and the runs record which one)."""
    return margin_values(json.loads(path.read_text(encoding="utf-8"))) if path.is_file() else {}
