"""``ikmo data prepare`` on a whole corpus, timed per file, with the conversion audit.

    python benchmarks/data_prepare.py [--corpus open] [--source ../shared/data] [--sample N]
                                      [--workers 1] [--plots DIR] [--out DIR]

Unpacks and converts into a fresh folder (a temporary one unless ``--out``), then prints one
row per source file (skeleton map, frame rates, clips, seconds, worst decode error), the
totals, and a side-by-side of this reader against bvhio on three files. The acceptance
lines: the open corpus in under 5 minutes; every clip decoded within 2 cm of the retargeted
source joints.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from ikmo.data import plot_clip, prepare, read_bvh
from ikmo.data.corpora import default_source


def _bvhio_ratio(console: Console, sources: list[Path]) -> None:
    try:
        import bvhio
    except ImportError:
        console.print("(bvhio not installed: no reader comparison)")
        return
    table = Table(title="BVH reading + forward kinematics of every frame: ikmo vs bvhio")
    for col in ("file", "frames", "joints", "ikmo (s)", "bvhio (s)", "ratio"):
        table.add_column(col, justify="right")
    for path in sources:
        t0 = time.perf_counter()
        clip = read_bvh(path)
        clip.global_positions()
        ours = time.perf_counter() - t0
        t0 = time.perf_counter()
        root = bvhio.readAsHierarchy(str(path))
        layout = root.layout()
        for f in range(clip.frames):
            root.loadPose(f)
            [j.PositionWorld for j, _, _ in layout]
        theirs = time.perf_counter() - t0
        table.add_row(path.name, str(clip.frames), str(clip.n_joints), f"{ours:.3f}", f"{theirs:.3f}", f"{theirs / ours:.0f}×")
    console.print(table)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--corpus", default="open", choices=("open", "bandai2"))
    parser.add_argument("--source", type=Path, default=None)
    parser.add_argument("--sample", type=int, default=None)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--no-mirror", action="store_true")
    parser.add_argument("--out", type=Path, default=None, help="keep the result here (default: a temporary folder)")
    parser.add_argument("--plots", type=Path, default=None, help="draw one clip per skeleton map into this folder")
    args = parser.parse_args()
    console = Console(width=170)
    source = args.source or default_source()
    tmp = None
    if args.out is None:
        tmp = tempfile.TemporaryDirectory(prefix="ikmo-bench-")
        out = Path(tmp.name)
    else:
        out = args.out
    t0 = time.perf_counter()
    folder = prepare(source, out, corpora=(args.corpus,), mirror=not args.no_mirror, sample=args.sample, workers=args.workers)
    total = time.perf_counter() - t0
    report = json.loads((folder / "convert_report.json").read_text())

    table = Table(title=f"ikmo data prepare --corpus {args.corpus}: time per file")
    for col in ("file", "status", "map", "fps (header → used)", "frames @20", "clips", "seconds", "worst decode (mm)"):
        table.add_column(col, justify="right" if col in ("frames @20", "clips", "seconds", "worst decode (mm)") else "left")
    worst_err = worst_angle = worst_shift = 0.0
    per_map: dict[str, str] = {}
    for f in report["files"]:
        err = max((c["audit"]["max_joint_error_m"] for c in f["clips"]), default=0.0)
        worst_err = max(worst_err, err)
        worst_angle = max([worst_angle] + [c["audit"]["max_bone_angle_deg"] for c in f["clips"]])
        worst_shift = max([worst_shift] + [c["audit"]["max_length_retarget_shift_m"] for c in f["clips"]])
        if f["clips"] and f["joint_map"] not in per_map:
            per_map[f["joint_map"]] = f["clips"][0]["id"]
        header = f"{f['fps_header']:.4g}" if f["fps_header"] else "-"
        used = f"{f['fps_used']:.4g}" if f["fps_used"] else "-"
        name = Path(f["source"]).as_posix().split(f"sources/{args.corpus}/")[-1]
        table.add_row(
            name, f["status"] if f["status"] != "skipped" else f"skipped: {f['reason'][:50]}", f["joint_map"],
            f"{header} → {used}", str(f["frames_20fps"]), str(len(f["clips"])), f"{f['seconds']:.2f}", f"{err * 1000:.4f}",
        )  # fmt: skip
    console.print(table)
    secs = [f["seconds"] for f in report["files"] if f["status"] == "converted"]
    summary = Table(title="totals", show_header=False)
    summary.add_row("files converted / skipped", f"{report['files_converted']} / {report['files_skipped']}")
    summary.add_row("clips (mirrored)", f"{report['clips']} ({report['mirrored_clips']})")
    summary.add_row("feature frames", f"{report['frames']} ({report['frames'] / 20 / 60:.1f} min at 20 fps)")
    summary.add_row("splits", ", ".join(f"{k} {v}" for k, v in report["splits"].items()))
    summary.add_row("time per file: mean / median / max", f"{statistics.mean(secs):.2f} / {statistics.median(secs):.2f} / {max(secs):.2f} s")
    summary.add_row("conversion (convert step)", f"{report['seconds']:.1f} s")
    summary.add_row("prepare total (unpack + convert + stats)", f"{total:.1f} s")
    summary.add_row("under 5 minutes", "yes" if total < 300 else "NO")
    summary.add_row("worst decoded-vs-retargeted joint error", f"{worst_err * 1000:.4f} mm (line: 20 mm)")
    summary.add_row("worst bone-direction error", f"{worst_angle:.4f}°")
    summary.add_row("largest shift from HumanML3D's bone lengths (info)", f"{worst_shift * 100:.1f} cm")
    console.print(summary)
    for s in report["skipped"]:
        console.print(f"  skipped {Path(s['source']).name}: {s['reason']}")
    if args.corpus == "open":
        unpacked = out / "sources" / "open"
        _bvhio_ratio(console, [unpacked / p for p in ("cmu-bvh/cmu_12_01_walk.bvh", "cmu-iclone-bvh/subjects/007/007_01.bvh", "momask/template.bvh")])
    if args.plots is not None:
        args.plots.mkdir(parents=True, exist_ok=True)
        for name, clip_id in per_map.items():
            console.print(f"{name}: {plot_clip(folder, clip_id, args.plots / f'{clip_id}.png')}")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
