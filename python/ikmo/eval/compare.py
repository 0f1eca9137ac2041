"""``ikmo eval compare A B``: one row of two evaluation runs, compared motion by motion.

Both runs must have evaluated the same motions at the same levels with the same seeds (then
their windows, control frames and initial noise are the same, so the comparison is paired).
Per-motion metrics come from each run's ``per_motion.npz`` (R-precision as each pair's hits
over the protocol's batches, the same batches and captions in both runs); FID and KID are
recomputed on bootstrap resamples of the motions against the run's reference embeddings.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ikmo.errors import DataError
from ikmo.eval import stats
from ikmo.eval.margins import committed_margins
from ikmo.eval.records import PER_MOTION_KEYS
from ikmo.eval.tables import COLUMNS, load_results

PER_MOTION_FILE = "per_motion.npz"


def load_per_motion(folder: Path, row: str) -> dict[str, np.ndarray]:
    path = Path(folder) / PER_MOTION_FILE
    if not path.is_file():
        raise DataError(f"{path}: missing (results written before per-motion files existed; rerun `ikmo eval`)")
    with np.load(path, allow_pickle=False) as z:
        found = {k.split("/", 1)[1]: z[k] for k in z.files if k.split("/", 1)[0] == row}
        rows = sorted({k.split("/", 1)[0] for k in z.files})
    if not found:
        raise DataError(f"{path}: no row {row!r} (it has: {', '.join(rows)})")
    return found


def compare_runs(a: Path, b: Path, row: str = "ours", resamples: int = 1000, row_b: str | None = None) -> list[dict[str, Any]]:
    """Paired comparisons ``A − B`` of ``row`` (of B: ``row_b``, default the same) for every shared
    metric, Holm-corrected. Two rows of one run pair too (``a == b``): the rotation study's
    models under the same rotated poses."""
    ra, rb = load_results(a), load_results(b)
    for key in ("items",):
        if ra["data"].get(key) != rb["data"].get(key):
            raise ValueError(f"{a} and {b} evaluated different test motions: a paired comparison needs the same ones")
    for key in ("levels", "seeds", "seed"):
        if ra["protocol"].get(key) != rb["protocol"].get(key):
            raise ValueError(f"{a} and {b} differ in protocol {key} ({ra['protocol'].get(key)} vs {rb['protocol'].get(key)})")
    pa, pb = load_per_motion(Path(a), row), load_per_motion(Path(b), row_b or row)
    n = pa["emb"].shape[2]
    idx = stats.bootstrap_indices(n, resamples, 0)
    found = []
    values: dict[str, tuple[float, float]] = {}
    # Metrics judged by closeness to real motion (jerk) are compared as distances to the real
    # row of the same motions and windows: lower is then better, whichever side of real A is.
    try:
        real = load_per_motion(Path(a), "real") if row != "real" else {}
    except DataError:
        real = {}
    to_real: set[str] = set()
    # Runs written before the per-pair text-match values were stored lack them: compared where both have them.
    for name in (*PER_MOTION_KEYS, *stats.MATCH_KEYS):
        if name in pa and name in pb:
            ea, eb = stats.per_motion_estimate(pa[name]), stats.per_motion_estimate(pb[name])
            values[name] = (float(ea), float(eb))
            ra_, rb_ = stats.per_motion_replicates(pa[name], idx), stats.per_motion_replicates(pb[name], idx)
            if COLUMNS.get(name, ("", ""))[1] == "real" and name in real:
                er, rr = stats.per_motion_estimate(real[name]), stats.per_motion_replicates(real[name], idx)
                ea, eb, ra_, rb_ = abs(ea - er), abs(eb - er), np.abs(ra_ - rr), np.abs(rb_ - rr)
                to_real.add(name)
            found.append(stats.compare(name, "A", "B", "mean", ea, eb, ra_, rb_))
    ref_path = ra.get("reference", {}).get("cache")
    if ref_path and Path(ref_path).is_file():
        with np.load(ref_path, allow_pickle=False) as z:
            ref = stats.Reference(z["emb"])
        sets = stats.half_samples(n, min(200, resamples), 0)

        def dist(emb: np.ndarray, pick: np.ndarray | None) -> np.ndarray:
            vals = []
            for s in range(emb.shape[0]):
                for li in range(emb.shape[1]):
                    e = emb[s, li] if pick is None else emb[s, li, pick]
                    vals.append([ref.fid(e), ref.kid(e)])
            return np.mean(vals, axis=0)

        est_a, est_b = dist(pa["emb"], None), dist(pb["emb"], None)
        rep_a = np.array([dist(pa["emb"], p) for p in sets])
        rep_b = np.array([dist(pb["emb"], p) for p in sets])
        for k, name in enumerate(("fid", "kid")):
            values[name] = (float(est_a[k]), float(est_b[k]))
            found.append(stats.compare(name, "A", "B", "mean", float(est_a[k]), float(est_b[k]), rep_a[:, k], rep_b[:, k], spread=True))
    margins = committed_margins()
    out = []
    for c in stats.holm(found, margins):
        row = c.to_dict()
        row["value_a"], row["value_b"] = values[c.metric]
        row["judged"] = "distance to real" if c.metric in to_real else "value"
        row["non_inferiority"] = non_inferiority(row)
        out.append(row)
    return out


def non_inferiority(c: dict[str, Any]) -> str:
    """Is A no worse than B by more than the margin? ``"non-inferior"`` when the whole 95 %
    interval of A − B stays on the good side of the margin (a tie counts as not worse), ``"worse"`` when it lies wholly
    beyond it, ``"inconclusive"`` otherwise (or without a margin). For metrics judged by
    closeness to real (diversity) both sides count."""
    margin = c.get("margin")
    if margin is None:
        return "inconclusive"
    direction = "down" if c.get("judged") == "distance to real" else COLUMNS.get(c["metric"], ("", "down"))[1]
    lo, hi = c["lo"], c["hi"]
    if direction == "up":
        lo, hi = -hi, -lo  # worse = lower
    elif direction != "down":
        return "non-inferior" if -margin <= lo and hi <= margin else ("worse" if lo > margin or hi < -margin else "inconclusive")
    if hi <= margin:  # an exact tie (both runs meet a control exactly) is not worse
        return "non-inferior"
    return "worse" if lo > margin else "inconclusive"


def render(found: list[dict[str, Any]], a: Path, b: Path, row: str, row_b: str | None = None) -> str:
    head = f"{row}: A = {a}, B = {b}" if row_b in (None, row) else f"A = {row} of {a}, B = {row_b} of {b}"
    lines = [f"{head} (A − B, paired over the same motions and seeds)", "",
             f"{'metric':28s} {'A':>10s} {'B':>10s} {'A − B':>11s}  {'95 % interval':>24s}  {'p (Holm)':>9s}  "
             f"{'margin':>9s}  {'difference':13s} A vs B"]
    for c in found:
        title = COLUMNS.get(c["metric"], (c["metric"],))[0]
        margin = "–" if c["margin"] is None else f"{c['margin']:.4g}"
        verdict = "finding" if c["finding"] else "within noise"
        lines.append(f"{title[:28]:28s} {c['value_a']:>10.4g} {c['value_b']:>10.4g} {c['difference']:>11.4g}  "
                     f"[{c['lo']:>10.4g}, {c['hi']:>10.4g}]  {c['p_holm']:>9.3g}  {margin:>9s}  {verdict:13s} {c['non_inferiority']}")
    worse = [c["metric"] for c in found if c["non_inferiority"] != "non-inferior"]
    lines += ["", "A is non-inferior to B on every metric (no 95 % interval reaches its margin on the worse side)" if not worse
              else f"not shown non-inferior: {', '.join(worse)}"]
    return "\n".join(lines)
