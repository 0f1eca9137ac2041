"""Markdown tables in the paper's layout, built from ``results.json`` files, and a check of
the paper's claims against the numbers.

Tables (numbers are means over the sparsity levels and seeds, ± half the 95 % bootstrap
interval over the motions): 1 — comparison (FID, R-precision, Diversity, foot skating, control
errors); 3 — Pose Dist; 4 — ablation of the two stages; 5 — the rotation study. **Bold** is
the best method in a column, *italic* the second (Real excluded; for → the value closest to
Real's wins). Several results files (several checkpoints) give one row per model.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ikmo.errors import DataError

MEAN = "mean"

# metric key → (column title, direction: "down", "up" or "real", digits)
COLUMNS: dict[str, tuple[str, str, int]] = {
    "fid": ("FID ↓", "down", 3),
    "r_precision_top1": ("R-precision (Top-1) ↑", "up", 3),
    "r_precision_top2": ("R-precision (Top-2) ↑", "up", 3),
    "r_precision_top3": ("R-precision (Top-3) ↑", "up", 3),
    "matching_score": ("Matching score ↓", "down", 3),
    "diversity": ("Diversity →", "real", 3),
    "multimodality": ("MModality ↑", "up", 3),
    "skating_ratio": ("Foot skating ratio ↓", "down", 4),
    "traj_err_50": ("Traj.err. (50 cm) ↓", "down", 4),
    "loc_err_50": ("Loc.err. (50 cm) ↓", "down", 4),
    "traj_err_20": ("Traj.err. (20 cm) ↓", "down", 4),
    "loc_err_20": ("Loc.err. (20 cm) ↓", "down", 4),
    "avg_err": ("Avg.err. (m) ↓", "down", 4),
    "pose_dist": ("Pose Dist (m) ↓", "down", 4),
    "pelvis_traj_err_50": ("Pelvis Traj.err. (50 cm) ↓", "down", 4),
    "pelvis_avg_err": ("Pelvis Avg.err. (m) ↓", "down", 4),
    "keyframe_jerk": ("Keyframe jerk (m/frame³) →", "real", 5),
    "kid": ("KID ↓", "down", 4),
    "jerk": ("Jerk (m/frame³) →", "real", 5),
    "foot_penetration": ("Foot penetration (m) ↓", "down", 4),
    "foot_float": ("Foot float (m) ↓", "down", 4),
    "feet_below_floor": ("Feet below floor (share of frames) ↓", "down", 4),
    "bone_cv": ("Bone-length CV ↓", "down", 4),
    "inbetween_error": ("In-between error, global (m) ↓", "down", 4),
    "inbetween_error_local": ("In-between error, pelvis-relative (m) ↓", "down", 4),
}


def load_results(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A ``results.json`` (or the folder holding one)."""
    p = Path(path)
    if p.is_dir():
        p = p / "results.json"
    if not p.is_file():
        raise DataError(f"{p}: no results file (run `ikmo eval` first, or pass --results FILE)")
    try:
        res = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise DataError(f"{p}: not valid JSON ({e})") from None
    if res.get("format") != "ikmo-eval-results":
        raise DataError(f"{p}: format is {res.get('format')!r}, expected 'ikmo-eval-results'")
    res["_path"] = str(p)
    return res


def metric(res: dict[str, Any], method: str, name: str, level: str = MEAN) -> dict[str, Any] | None:
    for row in res["rows"]:
        if row["method"] == method and row["level"] == level:
            m = row["metrics"].get(name)
            if m is not None and m.get("mean") is not None and math.isfinite(m["mean"]):
                return m
    return None


def has_method(res: dict[str, Any], method: str) -> bool:
    return any(r["method"] == method for r in res["rows"])


def fmt(m: dict[str, Any] | None, digits: int) -> str:
    if m is None:
        return "–"
    text = f"{m['mean']:.{digits}f}"
    ci = m.get("ci95")
    if ci is not None and math.isfinite(ci):
        text += f" ± {ci:.{digits}f}"
    return text


@dataclass
class Row:
    label: str
    cells: dict[str, dict[str, Any] | None]
    extra: tuple[str, ...] = ()  # leading text columns (condition, eval rotations)
    is_real: bool = False


def _rank(rows: list[Row], key: str, direction: str) -> dict[int, int]:
    """Row index → 1 (best) or 2 (second) for one column."""
    real = next((r.cells.get(key) for r in rows if r.is_real), None)
    scored = []
    for i, r in enumerate(rows):
        m = r.cells.get(key)
        if r.is_real or m is None:
            continue
        v = m["mean"]
        if direction == "down":
            scored.append((v, i))
        elif direction == "up":
            scored.append((-v, i))
        elif real is not None:
            scored.append((abs(v - real["mean"]), i))
    scored.sort()
    out = {}
    distinct = sorted({s for s, _ in scored})
    for s, i in scored:
        rank = distinct.index(s) + 1
        if rank <= 2 and len(scored) > 1:
            out[i] = rank
    return out


def markdown_table(headers: list[str], keys: list[str], rows: list[Row]) -> str:
    titles = headers + [COLUMNS[k][0] for k in keys]
    lines = ["| " + " | ".join(titles) + " |", "|" + "|".join(["---"] * len(headers) + [":---:"] * len(keys)) + "|"]
    ranks = {k: _rank(rows, k, COLUMNS[k][1]) for k in keys}
    for i, r in enumerate(rows):
        cells = []
        for k in keys:
            text = fmt(r.cells.get(k), COLUMNS[k][2])
            rank = ranks[k].get(i)
            cells.append(f"**{text}**" if rank == 1 else f"*{text}*" if rank == 2 else text)
        lines.append("| " + " | ".join([r.label, *r.extra, *cells]) + " |")
    return "\n".join(lines)


def _rows(results: list[dict[str, Any]], spec: list[tuple[str, str, tuple[str, ...]]], keys: list[str], real: bool,
          level: str = MEAN) -> list[Row]:
    many = len(results) > 1
    rows = []
    if real:
        res = results[0]
        rows.append(Row("Real", {k: metric(res, "real", k, level) for k in keys}, ("-",) * len(spec[0][2]) if spec else (), True))
    for method, label, extra in spec:
        for res in results:
            if not has_method(res, method):
                continue
            name = f"{label} [{res['model']['name']}]" if many else label
            rows.append(Row(name, {k: metric(res, method, k, level) for k in keys}, extra))
    return rows


TABLE1_KEYS = ["fid", "r_precision_top3", "diversity", "skating_ratio", "traj_err_50", "loc_err_50", "avg_err"]
TABLE3_KEYS = ["pose_dist"]
TABLE4_KEYS = ["traj_err_50", "loc_err_50", "avg_err", "pose_dist", "skating_ratio"]
TABLE5_KEYS = ["fid", "r_precision_top3", "diversity"]
FULL_KEYS = ["fid", "r_precision_top1", "r_precision_top2", "r_precision_top3", "matching_score", "diversity",
             "multimodality", "skating_ratio", "traj_err_20", "traj_err_50", "loc_err_20", "loc_err_50", "avg_err",
             "pose_dist", "pelvis_traj_err_50", "pelvis_avg_err", "keyframe_jerk"]
LEVEL_KEYS = ["fid", "r_precision_top3", "skating_ratio", "traj_err_50", "loc_err_50", "avg_err", "pose_dist", "keyframe_jerk"]


def table1(results: list[dict[str, Any]]) -> str:
    spec = [("single-mechanism", "Single mechanism (OmniControl-style)", ("Pelvis+Keyframes",)),
            ("ours", "**Ours (w/ rotations)**", ("Pelvis+Keyframes",)),
            ("no-rotation", "**Ours (w/o rotations)**", ("Pelvis+Keyframes",))]
    return markdown_table(["Method", "Condition"], TABLE1_KEYS, _rows(results, spec, TABLE1_KEYS, True))


def table3(results: list[dict[str, Any]]) -> str:
    spec = [("single-mechanism", "Single mechanism (OmniControl-style)", ("Pelvis+Keyframes",)),
            ("ours", "**Ours**", ("Pelvis+Keyframes",))]
    return markdown_table(["Method", "Condition"], TABLE3_KEYS, _rows(results, spec, TABLE3_KEYS, True))


def table4(results: list[dict[str, Any]]) -> str:
    spec = [("no-optimization", "w/o Motion Optimization", ()), ("no-controlnet", "w/o Motion ControlNet", ()),
            ("no-foot-plant", "w/o foot planting", ()), ("ours", "**Ours**", ())]
    return markdown_table(["Method"], TABLE4_KEYS, _rows(results, spec, TABLE4_KEYS, False))


def table5(results: list[dict[str, Any]]) -> str:
    blocks = []
    for tag, pairs in (
        ("w/o Rotations", (("ours", "Ours (w/ rotations)"), ("no-rotation", "Ours (w/o rotations)"))),
        ("w/ Rotations", (("ours+rot", "Ours (w/ rotations)"), ("no-rotation+rot", "Ours (w/o rotations)"))),
    ):
        spec = [(key, label, (tag,)) for key, label in pairs]
        blocks.append(_rows(results, spec, TABLE5_KEYS, False))
    # Rank within each block (the paper bolds per evaluation setting); join the rendered blocks.
    rendered = [markdown_table(["Method", "Eval Rotations"], TABLE5_KEYS, rows).splitlines() for rows in blocks if rows]
    if not rendered:
        return markdown_table(["Method", "Eval Rotations"], TABLE5_KEYS, [])
    lines = rendered[0]
    for more in rendered[1:]:
        lines += more[2:]
    return "\n".join(lines)


def full_table(res: dict[str, Any]) -> str:
    spec = [(m["key"], m["label"] + (" + eval rotations" if m["eval_rotations"] else ""), ()) for m in res["methods"]]
    return markdown_table(["Method"], FULL_KEYS, _rows([res], spec, FULL_KEYS, True))


def level_table(res: dict[str, Any]) -> str:
    levels = res["protocol"]["levels"]
    rows = []
    for m in res["methods"]:
        label = m["label"] + (" + eval rotations" if m["eval_rotations"] else "")
        for level in (*levels, MEAN):
            rows.append(Row(label if level == levels[0] else "", {k: metric(res, m["key"], k, level) for k in LEVEL_KEYS},
                            (_level_name(level),)))
    # No ranking across levels: render without bold.
    titles = ["Method", "Level"] + [COLUMNS[k][0] for k in LEVEL_KEYS]
    lines = ["| " + " | ".join(titles) + " |", "|---|---|" + "|".join([":---:"] * len(LEVEL_KEYS)) + "|"]
    for r in rows:
        lines.append("| " + " | ".join([r.label, *r.extra] + [fmt(r.cells[k], COLUMNS[k][2]) for k in LEVEL_KEYS]) + " |")
    return "\n".join(lines)


def _level_name(level: str) -> str:
    if level == MEAN:
        return "mean"
    if level.startswith("every"):
        return f"every {level[5:]}th frame"
    return level if level.endswith("%") else f"{level} frame{'s' if level != '1' else ''}"


# --- the paper's claims ----------------------------------------------------------------------


@dataclass
class Claim:
    text: str
    holds: bool | None  # None: could not be checked (a method is missing)
    detail: str


def _better(res, a: str, b: str, key: str, lower: bool = True) -> tuple[bool | None, str]:
    ma, mb = metric(res, a, key), metric(res, b, key)
    if ma is None or mb is None:
        return None, f"{COLUMNS[key][0]}: not measured"
    va, vb = ma["mean"], mb["mean"]
    ok = va < vb if lower else va > vb
    ratio = f" ({vb / va:.2f}×)" if lower and va > 0 else ""
    sig = ""
    ca, cb = ma.get("ci95"), mb.get("ci95")
    if ca is not None and cb is not None and math.isfinite(ca) and math.isfinite(cb):
        sig = "; intervals overlap" if abs(va - vb) <= ca + cb else "; intervals apart"
    return ok, f"{COLUMNS[key][0].split(' ↓')[0].split(' ↑')[0]} {va:.4f} vs {vb:.4f}{ratio}{sig}"


def _claim(res, text: str, comparisons: list[tuple[str, str, str, bool]]) -> Claim:
    outcomes, details = [], []
    for a, b, key, lower in comparisons:
        ok, d = _better(res, a, b, key, lower)
        outcomes.append(ok)
        details.append(d)
    if any(o is None for o in outcomes):
        missing = sorted({x for a, b, _, _ in comparisons for x in (a, b) if not has_method(res, x)})
        return Claim(text, None, f"not checked: {', '.join(missing) or 'metric'} not evaluated")
    return Claim(text, all(outcomes), "; ".join(details))


def claims(res: dict[str, Any]) -> list[Claim]:
    """The paper's qualitative claims, each checked on this run's level-averaged means."""
    return [
        _claim(res, "Motion Optimization matters: the full model has lower control errors than w/o Motion Optimization "
               "(paper: >90 % lower Traj/Loc/Avg.err, Pose Dist 2.94× lower)",
               [("ours", "no-optimization", k, True) for k in ("traj_err_50", "loc_err_50", "avg_err", "pose_dist")]),
        _claim(res, "Motion ControlNet matters: the full model has lower control errors and Pose Dist than w/o Motion "
               "ControlNet (paper: Pose Dist 7.72× lower)",
               [("ours", "no-controlnet", k, True) for k in ("traj_err_50", "loc_err_50", "avg_err", "pose_dist")]),
        _claim(res, "The full model beats the single-mechanism (OmniControl-style) baseline on control errors",
               [("ours", "single-mechanism", k, True) for k in ("traj_err_50", "loc_err_50", "avg_err", "pose_dist")]),
        _claim(res, "Rotation training helps when evaluation poses are rotated: lower FID and higher R-precision than the "
               "model trained without rotations (paper: FID 0.238 vs 0.594)",
               [("ours+rot", "no-rotation+rot", "fid", True), ("ours+rot", "no-rotation+rot", "r_precision_top3", False)]),
    ]


def claims_markdown(res: dict[str, Any]) -> str:
    lines = []
    for c in claims(res):
        mark = "✅ holds" if c.holds else "❌ does not hold" if c.holds is False else "– not checked"
        lines.append(f"- **{mark}** — {c.text}. {c.detail}.")
    return "\n".join(lines)


def sampler_view(res: dict[str, Any]) -> dict[str, Any]:
    """``res`` with each method's rows replaced by its sampler-output rows (``key@raw``), the
    motion before finishing: finishing places every keyframe and trajectory point by
    construction, so the paper's control comparisons are made on what the sampler produced."""
    raw = {r["method"].split("@", 1)[0] for r in res["rows"] if r["method"].endswith("@raw")}
    if not raw:
        return res
    rows = []
    for r in res["rows"]:
        if r["method"].endswith("@raw"):
            rows.append({**r, "method": r["method"].split("@", 1)[0]})
        elif r["method"] not in raw:
            rows.append(r)
    return {**res, "rows": rows}


def paper_tables(results: list[dict[str, Any]]) -> str:
    """Tables 1, 3, 4 and 5 of the paper from one or several results files, with the claims,
    on the sampler's output (:func:`sampler_view`)."""
    if not results:
        raise DataError("no results to tabulate")
    results = [sampler_view(r) for r in results]
    first = results[0]
    parts = [
        "The paper's tables are made on the sampler's output (before finishing, which meets every control by construction).",
        "## Table 1 — comparison (pelvis + keyframes, mean over sparsity levels)",
        table1(results),
        "## Table 3 — Pose Dist",
        table3(results),
        "## Table 4 — ablation of the two stages",
        table4(results),
        "## Table 5 — rotation study",
        table5(results),
    ]
    for res in results:
        title = "## Claims of the paper, checked" + (f" — {res['model']['name']}" if len(results) > 1 else "")
        parts += [title, claims_markdown(res)]
    parts.append(protocol_note(first))
    return "\n\n".join(parts) + "\n"


def protocol_note(res: dict[str, Any]) -> str:
    p = res["protocol"]
    d = res["data"]
    ev = res["evaluator"]
    lines = [
        "### How these numbers were made",
        f"- Model `{res['model']['name']}` ({res['model']['path']}); data `{d['name']}` test split: "
        f"{d['evaluated_items']} of {d['test_items']} motions per sparsity level "
        f"({'the first ones' if p['first'] else 'stratified by source, at most one per take'}), levels {', '.join(p['levels'])}, "
        f"{p['seeds']} paired seed(s); mean over levels, ± = half the 95 % bootstrap interval over motions.",
        f"- Protocol `{p['name']}`: {p['steps'] or 'all'} sampling steps, eta {p['eta']}, text guidance {p['guidance_scale']}, "
        f"Motion Optimization overrides {p['guidance'] or 'none'}, jitter removal λ {p.get('smoothing', 0)}; R-precision batches of {p['r_precision_batch']}, "
        f"diversity over {min(p['diversity_pairs'], d['evaluated_items'])} pairs; multimodality over {p['mm_motions']} texts × "
        f"{p['mm_repeats']} samples at level {p['mm_level']} ({', '.join(p['mm_methods'])}); eval rotations up to ±{p['rotation_degrees']}°.",
        f"- Evaluator: {ev['kind']} ({ev['source']}); FID reference: {res['reference']['count']} real test motions.",
        f"- Control metrics: {res['control_targets']}.",
    ]
    lines += [f"- Note: {n}." for n in res.get("notes", [])]
    lines += [f"- Not evaluated: {s['label']} — {s['reason']}." for s in res.get("skipped", [])]
    if res.get("command"):
        lines.append(f"- Command: `{res['command']}` ({res['created']}, {res['timing']['total_seconds']:.0f} s).")
    return "\n".join(lines)
