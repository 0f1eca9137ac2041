"""The files of an evaluation: ``results.json`` (everything), ``per_motion.npz`` (each row's
embeddings and per-motion metrics, for ``ikmo eval compare``), ``results.csv`` (one row per
method and level), ``results.md`` (what users receive, realism, in-betweening, the paired
findings, the sanity rows, the noise floor, the sampler's output, per source, the paper's
tables) and plots per sparsity level. Every file is written atomically."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

from ikmo.eval import tables
from ikmo.utils.atomic import atomic_path, write_text_atomic

CSV_METRICS = [*tables.FULL_KEYS, "kid", "jerk", "foot_penetration", "foot_float", "feet_below_floor", "bone_cv", "inbetween_error", "inbetween_error_local"]


def write_csv(results: dict[str, Any], path: Path) -> None:
    buf = io.StringIO()
    w = csv.writer(buf)
    header = ["method", "label", "condition", "variant", "eval_rotations", "level"]
    for k in CSV_METRICS:
        header += [k, f"{k}_ci95"]
    w.writerow(header)
    for row in results["rows"]:
        line = [row["method"], row["label"], row["condition"], row["variant"] or "", row["eval_rotations"], row["level"]]
        for k in CSV_METRICS:
            m = row["metrics"].get(k)
            line += ["" if m is None or m["mean"] is None or not math.isfinite(m["mean"]) else f"{m['mean']:.6g}",
                     "" if m is None or m["ci95"] is None or not math.isfinite(m["ci95"]) else f"{m['ci95']:.6g}"]
        w.writerow(line)
    write_text_atomic(path, buf.getvalue())


MAIN_KEYS = ["fid", "kid", "r_precision_top3", "r_precision_top1", "diversity", "avg_err", "pose_dist", "multimodality"]
REALISM_KEYS = ["skating_ratio", "jerk", "foot_penetration", "foot_float", "feet_below_floor", "bone_cv", "keyframe_jerk"]
INBETWEEN_KEYS = ["inbetween_error_local", "inbetween_error"]
#: The sampler's output: what the learned parts meet of the controls by themselves, and how it moves.
RAW_KEYS = [*MAIN_KEYS, "traj_err_50", *REALISM_KEYS[:3], "feet_below_floor", "keyframe_jerk", *INBETWEEN_KEYS]


def _row_label(res: dict[str, Any], key: str) -> str:
    for r in res["rows"]:
        if r["method"] == key:
            return r["label"] + (" + eval rotations" if r.get("eval_rotations") else "")
    return key


def _stage_rows(res: dict[str, Any], stage: str, keys: list[str], level: str = tables.MEAN) -> list[tables.Row]:
    """Real and Interpolation, then every method's rows of ``stage`` ("finished" or "raw")."""
    out = []
    for key, is_real in (("real", True), ("interpolation", False)):
        if tables.has_method(res, key):
            out.append(tables.Row(_row_label(res, key), {k: tables.metric(res, key, k, level) for k in keys}, (), is_real))
    for m in res["methods"]:
        key = m["key"] if stage == "finished" else f"{m['key']}@raw"
        if tables.has_method(res, key):
            out.append(tables.Row(_row_label(res, key), {k: tables.metric(res, key, k, level) for k in keys}))
    return out


def inbetween_table(res: dict[str, Any]) -> str:
    levels = [lv for lv in res["protocol"]["levels"] if lv != "100%"]
    titles = ["Method", *[f"{tables._level_name(lv)} (pelvis-rel. / global, m)" for lv in levels]]
    lines = ["| " + " | ".join(titles) + " |", "|---|" + "|".join([":---:"] * len(levels)) + "|"]
    keys = ["interpolation", *[m["key"] for m in res["methods"]], *[f"{m['key']}@raw" for m in res["methods"][:1]]]
    for key in keys:
        if not tables.has_method(res, key):
            continue
        cells = []
        for lv in levels:
            loc, glob = tables.metric(res, key, "inbetween_error_local", lv), tables.metric(res, key, "inbetween_error", lv)
            cells.append(f"{tables.fmt(loc, 3)} / {tables.fmt(glob, 3)}")
        lines.append("| " + " | ".join([_row_label(res, key), *cells]) + " |")
    return "\n".join(lines)


def comparisons_table(res: dict[str, Any]) -> str:
    comps = res.get("comparisons") or []
    if not comps:
        return "No comparisons (one method only)."
    lines = ["| A − B | Metric | Difference | 95 % interval | p (Holm) | Margin | Verdict |", "|---|---|---:|:---:|---:|---:|---|"]
    for c in comps:
        title = tables.COLUMNS.get(c["metric"], (c["metric"],))[0]
        digits = tables.COLUMNS.get(c["metric"], ("", "", 4))[2]
        margin = "–" if c.get("margin") is None else f"{c['margin']:.{digits}f}"
        verdict = "**finding**" if c["finding"] else "within noise"
        lo, hi = c["lo"], c["hi"]
        interval = "–" if lo is None or hi is None else f"[{lo:.{digits}f}, {hi:.{digits}f}]"
        lines.append(f"| {_row_label(res, c['a'])} − {_row_label(res, c['b'])} | {title} | {c['difference']:.{digits}f} | "
                     f"{interval} | {_p(c.get('p_holm'))} | {margin} | {verdict} |")
    return "\n".join(lines)


def _p(p: Any) -> str:
    return "–" if p is None or not math.isfinite(p) else f"{p:.3g}"


def findings(res: dict[str, Any]) -> str:
    """The comparisons in words, per pair of rows: what is a finding, what is within noise."""
    pairs: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for c in res.get("comparisons") or []:
        pairs.setdefault((c["a"], c["b"]), []).append(c)
    lines = []
    for (a, b), cs in pairs.items():
        found = [c for c in cs if c["finding"]]
        names = ", ".join(f"{tables.COLUMNS.get(c['metric'], (c['metric'],))[0]} {c['difference']:+.4g}" for c in found)
        quiet = ", ".join(tables.COLUMNS.get(c["metric"], (c["metric"],))[0] for c in cs if not c["finding"])
        lines.append(f"- **{_row_label(res, a)} vs {_row_label(res, b)}** — findings: {names or 'none'}; within noise: {quiet or 'nothing'}.")
    return "\n".join(lines) or "No comparisons."


def sanity_table(res: dict[str, Any]) -> str:
    s = res.get("sanity")
    if not s:
        return ""
    lines = [f"R-precision in batches of {s['batch_size']} pairs of distinct content ({s['batches_per_level']} batch draws per level and seed):", "",
             "| Captions | Top-1 | Top-2 | Top-3 |", "|---|:---:|:---:|:---:|"]
    for who, label in (("real", "Real motions, their own captions"), ("shuffled", "Real motions, shuffled captions"), ("chance", "Chance")):
        lines.append(f"| {label} | " + " | ".join(f"{s[f'r_precision_top{k}'][who]:.3f}" for k in (1, 2, 3)) + " |")
    return "\n".join(lines)


def margins_table(res: dict[str, Any]) -> str:
    m = res.get("margins") or {}
    if not m.get("metrics"):
        return "No margins file applies to this evaluator and dataset: differences are judged by the paired test alone."
    cells = ", ".join(f"{tables.COLUMNS.get(k, (k,))[0]} {v:.4g}" for k, v in sorted(m["metrics"].items()) if k in tables.COLUMNS)
    return f"Margins from `{m['source']}` (the smallest difference the default protocol can tell from noise): {cells}."


def source_table(res: dict[str, Any]) -> str:
    per = res.get("per_source") or {}
    keys = ["r_precision_top3", "avg_err", "skating_ratio", "jerk", "foot_penetration", "inbetween_error_local"]
    titles = ["Row", "Source", "Motions", *[tables.COLUMNS[k][0] for k in keys]]
    lines = ["| " + " | ".join(titles) + " |", "|---|---|---:|" + "|".join([":---:"] * len(keys)) + "|"]
    for row, sources in per.items():
        for i, (source, mets) in enumerate(sources.items()):
            cells = [tables.fmt(mets.get(k), tables.COLUMNS[k][2]) for k in keys]
            lines.append("| " + " | ".join([_row_label(res, row) if i == 0 else "", source, str(mets["motions"]), *cells]) + " |")
    return "\n".join(lines)


def _source_filter(p: dict) -> str:
    """The protocol's source filter in words ('' when it keeps every source)."""
    parts = []
    if p.get("sources"):
        parts.append(f"only the sources {', '.join(p['sources'])}")
    if p.get("exclude_sources"):
        parts.append(f"without the sources {', '.join(p['exclude_sources'])}")
    return f"; {'; '.join(parts)}" if parts else ""


def header(res: dict[str, Any]) -> str:
    m, p, d = res.get("machine", {}), res["protocol"], res["data"]
    t = res["timing"]
    took = f"{t['total_seconds'] / 60:.1f} min"
    if t.get("resumed_shards"):
        took += (f" (reusing {t['resumed_shards']} finished shards; an uninterrupted run: "
                 f"{t['uninterrupted_seconds'] / 60:.1f} min)")
    lines = [f"- Made {res['created']} by `{res.get('command', 'ikmo eval')}` in {took} "
             f"on {m.get('platform', '?')} ({m.get('cpus', '?')} CPUs, {m.get('torch_threads', '?')} torch threads, "
             f"device {m.get('device', 'cpu')}, {m.get('ranks', 1)} rank(s)).",
             f"- Protocol `{p['name']}`: {d['evaluated_items']} test motions of {d['test_items']} ({d.get('takes', '?')} takes, "
             f"{d.get('contents', '?')} distinct contents; sources {d.get('sources', {})}), levels {', '.join(p['levels'])}, "
             f"{p['seeds']} paired seed(s), {p['steps'] or 'all'} sampling steps, jitter removal λ {p.get('smoothing', 0)}"
             f"{_source_filter(p)}.",
             "- ± is half the 95 % bootstrap interval over the motions (seeds and levels averaged per motion; FID, KID and "
             "diversity: 1.96 standard deviations over half-samples); comparisons are paired (the same resamples for both "
             "rows), Holm-corrected over the whole report, and a finding must also exceed the margin."]
    return "\n".join(lines)


def markdown(results: dict[str, Any]) -> str:
    res = results
    title = f"# ikmo evaluation — model `{res['model']['name']}` on `{res['data']['name']}`"
    parts = [
        title, header(res),
        "## What users receive (finished motions, mean over levels)",
        tables.markdown_table(["Method"], MAIN_KEYS, _stage_rows(res, "finished", MAIN_KEYS)),
        "### Realism and in-betweening",
        tables.markdown_table(["Method"], REALISM_KEYS + INBETWEEN_KEYS[:1], _stage_rows(res, "finished", REALISM_KEYS + INBETWEEN_KEYS[:1])),
        "## In-betweening",
        "Mean joint error of the frames with no control, against the real motion the controls came from. With 1–2 "
        "keyframes the in-between is ambiguous (many motions fit), so only the denser levels say much.",
        inbetween_table(res),
        "## Findings", findings(res),
        "## Comparisons", comparisons_table(res),
        "## Sanity rows", sanity_table(res),
        "## Noise floor", margins_table(res),
        "## The sampler's output (before finishing)",
        tables.markdown_table(["Method"], RAW_KEYS, _stage_rows(res, "raw", RAW_KEYS)),
        "## Per source (finished, mean over levels)", source_table(res),
        tables.paper_tables([res]).rstrip(),
        "## Per sparsity level (finished)", tables.level_table(res),
        "![control errors per sparsity level](control_errors.png)", "![motion quality per sparsity level](quality.png)",
        "![realism and in-betweening per sparsity level](realism.png)",
    ]
    return "\n\n".join(parts) + "\n"


def summary_text(res: dict[str, Any]) -> str:
    """What ``ikmo eval`` prints: the main table and the findings."""
    return "\n\n".join([tables.markdown_table(["Method"], MAIN_KEYS, _stage_rows(res, "finished", MAIN_KEYS)),
                          tables.markdown_table(["Method"], REALISM_KEYS + INBETWEEN_KEYS[:1],
                                                _stage_rows(res, "finished", REALISM_KEYS + INBETWEEN_KEYS[:1])),
                          findings(res)])


_STYLE = {"ours": ("#5b3fa0", "-"), "no-optimization": ("#d1495b", "--"), "no-controlnet": ("#edae49", "--"), "no-foot-plant": ("#8d6a9f", "--"),
          "single-mechanism": ("#00798c", "-."), "ours+rot": ("#5b3fa0", ":"), "no-rotation": ("#66a182", "-"),
          "no-rotation+rot": ("#66a182", ":"), "real": ("#444444", "-"), "interpolation": ("#999999", ":")}


def plot(results: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = results["protocol"]["levels"]
    methods = [("real", "Real", False), ("interpolation", "Interpolation", False)]
    methods += [(m["key"], m["label"], m["eval_rotations"]) for m in results["methods"]]
    files = []
    for fname, keys, title in (
        ("control_errors.png", ["traj_err_50", "loc_err_50", "avg_err", "pose_dist"], "Control errors per sparsity level"),
        ("quality.png", ["fid", "r_precision_top3", "diversity", "skating_ratio"], "Motion quality per sparsity level"),
        ("realism.png", ["jerk", "foot_penetration", "bone_cv", "inbetween_error_local"], "Realism and in-betweening per sparsity level"),
    ):
        fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.8), dpi=110)
        for ax, key in zip(axes, keys, strict=True):
            for mkey, label, rotated in methods:
                if mkey in ("real", "interpolation") and fname == "control_errors.png":
                    continue
                ys, es = [], []
                for lv in levels:
                    m = tables.metric(results, mkey, key, lv)
                    ys.append(m["mean"] if m else math.nan)
                    es.append(m["ci95"] if m and m.get("ci95") is not None and math.isfinite(m["ci95"]) else 0.0)
                if all(math.isnan(y) for y in ys):
                    continue
                color, ls = _STYLE.get(mkey, ("#888888", "-"))
                name = label + (" + eval rot." if rotated else "")
                ax.errorbar(range(len(levels)), ys, yerr=es, color=color, ls=ls, marker="o", ms=4, capsize=3, label=name)
            ax.set_xticks(range(len(levels)), [lv if lv.endswith("%") else f"1/{lv[5:]}" if lv.startswith("every") else f"{lv} fr."
                                               for lv in levels])
            ax.set_xlabel("control sparsity")
            ax.set_title(tables.COLUMNS[key][0])
            ax.grid(alpha=0.3)
            if key in ("traj_err_50", "loc_err_50", "avg_err", "pose_dist", "fid") and _positive(ax):
                ax.set_yscale("log")
        handles, labels = axes[0].get_legend_handles_labels()
        for ax in axes[1:]:
            h, la = ax.get_legend_handles_labels()
            for hh, ll in zip(h, la, strict=True):
                if ll not in labels:
                    handles.append(hh)
                    labels.append(ll)
        fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=8, frameon=False)
        fig.suptitle(f"{title} — model {results['model']['name']}, {results['data']['evaluated_items']} test motions")
        fig.tight_layout(rect=(0, 0.12, 1, 0.95))
        path = out / fname
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
        plt.close(fig)
        files.append(path)
    return files


def _positive(ax) -> bool:
    ys = [y for line in ax.get_lines() for y in line.get_ydata() if isinstance(y, float) and math.isfinite(y)]
    return bool(ys) and min(ys) > 0 and max(ys) / min(ys) > 20


def _finite(obj: Any) -> Any:
    """NaN and infinity → ``null`` (strict JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return _finite(obj.item())
    return obj


def write_results(results: dict[str, Any], out: str | Path) -> dict[str, Path]:
    """Write every file of ``results`` into the folder ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "results.json", "csv": out / "results.csv", "markdown": out / "results.md"}
    per_motion = results.get("_per_motion")
    if per_motion:
        import numpy as np

        paths["per_motion"] = out / "per_motion.npz"
        with atomic_path(paths["per_motion"]) as tmp:
            np.savez_compressed(tmp, **{f"{row}/{k}": v for row, arrays in per_motion.items() for k, v in arrays.items()})
    clean = _finite({k: v for k, v in results.items() if not k.startswith("_")})
    write_text_atomic(paths["json"], json.dumps(clean, indent=1, allow_nan=False, default=str))
    write_csv(results, paths["csv"])
    write_text_atomic(paths["markdown"], markdown(results))
    for p in plot(results, out):
        paths[p.stem] = p
    return paths


def rejudge(results: dict[str, Any], margins: dict[str, Any]) -> dict[str, Any]:
    """``results`` with its comparisons judged against ``margins`` (a margins file's content):
    the tests and their Holm adjustment are unchanged, the verdicts follow the new margins."""
    from ikmo.eval import stats
    from ikmo.eval.margins import margin_values

    values = margin_values(margins)
    fields = stats.Comparison.__dataclass_fields__
    comps = [stats.Comparison(**{k: v for k, v in c.items() if k in fields}) for c in results.get("comparisons") or []]
    judged = [c.to_dict() for c in stats.holm(comps, values)]
    return {**results, "comparisons": judged, "margins": {"source": margins.get("_path"), "metrics": values}}
