"""Publish a default run: ``docs/results.md`` is the run's ``results.md`` (its plots copied to
``docs/results/``), and the README's results block is rewritten from the same
``results.json``, so the front page and the report cannot disagree. The supplements already in
``docs/results.md`` (the cross-joint table, the ``--fill`` comparison) are kept;
``--cross-joint DIR`` replaces the cross-joint one from an ``ikmo eval cross-joint`` folder.

    python -m ikmo.eval.publish RUN_FOLDER [--repo .] [--cross-joint DIR]
"""

from __future__ import annotations

import argparse
import math
import re
import shutil
from pathlib import Path
from typing import Any

from ikmo.eval.tables import COLUMNS, has_method, load_results, metric
from ikmo.utils.atomic import write_text_atomic

BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
PLOTS = ("control_errors.png", "quality.png", "realism.png")
README_ROWS = (("real", "real motions"), ("interpolation", "interpolation of the controls"),
               ("single-mechanism", "single mechanism (OmniControl-style)"), ("ours", "**ours**"),
               ("no-controlnet", "w/o Motion ControlNet"), ("no-optimization", "w/o Motion Optimization"),
               ("no-optimization@raw", "w/o Motion Optimization, sampler output (what the ControlNet carries)"))
README_KEYS = ("fid", "r_precision_top3", "avg_err", "traj_err_50", "jerk", "foot_penetration", "feet_below_floor", "inbetween_error_local")


def _cell(m: dict[str, Any] | None, digits: int) -> str:
    if m is None or m.get("mean") is None or not math.isfinite(m["mean"]):
        return "–"
    return f"{m['mean']:.{digits}f}"


def _minutes(timing: dict[str, Any]) -> str:
    secs = timing.get("uninterrupted_seconds") or timing["total_seconds"]
    return f"{secs / 60:.0f}"


def readme_block(res: dict[str, Any]) -> str:
    """The README's short table: what users receive, mean over levels and seeds."""
    p, d = res["protocol"], res["data"]
    head = ["method", *[COLUMNS[k][0] for k in README_KEYS]]
    lines = [BEGIN,
             f"What users receive (the finished motion) on {d['evaluated_items']} held-out test motions × "
             f"{len(p['levels'])} control levels ({', '.join(p['levels'])}) × {p['seeds']} paired seeds, measured "
             f"{res['created'][:10]} with `{res.get('command', 'ikmo eval')}` ({_minutes(res['timing'])} min, "
             f"{res.get('machine', {}).get('cpus', '?')}-core CPU). In-between error: pelvis-relative, frames with no control."
             + (" The last row is the sampler's output before finishing, with Motion Optimization off: how close the "
                "ControlNet alone brings the motion to the controls." if has_method(res, "no-optimization@raw") else ""),
             "", "| " + " | ".join(head) + " |", "|---|" + "|".join(["---:"] * len(README_KEYS)) + "|"]
    for key, label in README_ROWS:
        if not any(r["method"] == key for r in res["rows"]):
            continue
        cells = [_cell(metric(res, key, k), COLUMNS[k][2]) for k in README_KEYS]
        lines.append("| " + " | ".join([label, *cells]) + " |")
    lines.append(END)
    return "\n".join(lines)


def section(name: str, body: str) -> str:
    """A supplement of the report (``<!-- name:begin --> … <!-- name:end -->``): kept by every
    later publish of a default run until replaced."""
    return f"<!-- {name}:begin -->\n{body.strip()}\n<!-- {name}:end -->"


def sections(text: str) -> dict[str, str]:
    """The supplements in a report, by name."""
    return {m.group(1): m.group(0) for m in re.finditer(r"<!-- ([a-z-]+):begin -->.*?<!-- \1:end -->", text, flags=re.S)}


def with_section(text: str, name: str, block: str) -> str:
    """``text`` with its supplement ``name`` replaced by ``block`` (appended if it has none)."""
    old = sections(text).get(name)
    return text.replace(old, block) if old is not None else text.rstrip() + "\n\n" + block + "\n"


def cross_joint_block(folder: Path) -> str:
    """The report's cross-joint section from an ``ikmo eval cross-joint`` folder."""
    table = (Path(folder) / "cross_joint.md").read_text(encoding="utf-8").strip()
    return section("cross-joint", f"## Cross-joint control\n\n{table}")


def publish(run: Path, repo: Path, cross_joint: Path | None = None) -> tuple[Path, Path]:
    res = load_results(run)
    source = Path(run) / "results.md"
    text = source.read_text(encoding="utf-8")
    old = repo / "docs" / "results.md"
    kept = sections(old.read_text(encoding="utf-8")) if old.is_file() else {}
    if cross_joint is not None:
        kept["cross-joint"] = cross_joint_block(cross_joint)
    for name, block in kept.items():
        if name != "results":
            text = with_section(text, name, block)
    images = repo / "docs" / "results"
    images.mkdir(parents=True, exist_ok=True)
    for name in PLOTS:
        if (Path(run) / name).is_file():
            shutil.copyfile(Path(run) / name, images / name)
            text = text.replace(f"]({name})", f"](results/{name})")
    target = repo / "docs" / "results.md"
    write_text_atomic(target, text)
    readme = repo / "README.md"
    body = readme.read_text(encoding="utf-8")
    block = readme_block(res)
    if BEGIN in body and END in body:
        body = re.sub(re.escape(BEGIN) + ".*?" + re.escape(END), lambda _: block, body, flags=re.S)
    else:
        raise ValueError(f"{readme}: no {BEGIN} … {END} block to fill")
    write_text_atomic(readme, body)
    return target, readme


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path, help="folder of a default `ikmo eval` run")
    ap.add_argument("--repo", type=Path, default=Path("."), help="the repository root")
    ap.add_argument("--cross-joint", type=Path, default=None, help="an `ikmo eval cross-joint` folder to add")
    args = ap.parse_args()
    for p in publish(args.run, args.repo, args.cross_joint):
        print(f"written {p}")


if __name__ == "__main__":
    main()
