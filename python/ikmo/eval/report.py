"""The files of an evaluation: ``results.json`` (everything), ``results.csv`` (one row per
method and level), ``results.md`` (the paper's tables, per-level details, the claims) and
plots (control errors and motion quality per sparsity level, per method). Every file is
written atomically."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

from ikmo.eval import tables
from ikmo.utils.atomic import atomic_path, write_text_atomic

CSV_METRICS = tables.FULL_KEYS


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


def markdown(results: dict[str, Any]) -> str:
    title = f"# ikmo evaluation — model `{results['model']['name']}` on `{results['data']['name']}`"
    parts = [title, f"{results['created']}" + (f" · `{results['command']}`" if results.get("command") else ""),
             tables.paper_tables([results]).rstrip(),
             "## All metrics (mean over sparsity levels)", tables.full_table(results),
             "## Per sparsity level", tables.level_table(results),
             "![control errors per sparsity level](control_errors.png)", "![motion quality per sparsity level](quality.png)"]
    return "\n\n".join(parts) + "\n"


_STYLE = {"ours": ("#5b3fa0", "-"), "no-optimization": ("#d1495b", "--"), "no-controlnet": ("#edae49", "--"), "no-foot-plant": ("#8d6a9f", "--"),
          "single-mechanism": ("#00798c", "-."), "ours+rot": ("#5b3fa0", ":"), "no-rotation": ("#66a182", "-"),
          "no-rotation+rot": ("#66a182", ":"), "real": ("#444444", "-")}


def plot(results: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = results["protocol"]["levels"]
    methods = [("real", "Real", False)] + [(m["key"], m["label"], m["eval_rotations"]) for m in results["methods"]]
    files = []
    for fname, keys, title in (
        ("control_errors.png", ["traj_err_50", "loc_err_50", "avg_err", "pose_dist"], "Control errors per sparsity level"),
        ("quality.png", ["fid", "r_precision_top3", "diversity", "skating_ratio"], "Motion quality per sparsity level"),
    ):
        fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.8), dpi=110)
        for ax, key in zip(axes, keys, strict=True):
            for mkey, label, rotated in methods:
                if mkey == "real" and fname == "control_errors.png":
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
            ax.set_xticks(range(len(levels)), [lv if lv.endswith("%") else f"{lv} fr." for lv in levels])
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
    clean = _finite({k: v for k, v in results.items() if not k.startswith("_")})
    write_text_atomic(paths["json"], json.dumps(clean, indent=1, allow_nan=False, default=str))
    write_csv(results, paths["csv"])
    write_text_atomic(paths["markdown"], markdown(results))
    for p in plot(results, out):
        paths[p.stem] = p
    return paths
