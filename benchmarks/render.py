"""Headless figure rendering: the Rust viewer (software Vulkan) vs the matplotlib figure, one run.

    python -m benchmarks.render [--repeat 3] [--size 1280x720] [--video]

Renders a 196-frame motion (HumanML3D's real motion 012314 padded to 196 frames when the
shared folder is there, else a procedural walk) as the paper's onion-skin figure, and prints
median wall times (for ikmo-viewer: process start, Vulkan set-up, file reading and PNG
writing included, since that is what a user waits for) and their ratio to the matplotlib figure
(`ikmo.render`, lines rather than lit capsules, in-process). The acceptance target is under 5 s.
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from benchmarks.timing import median_time
from ikmo import viewer
from ikmo.motion_file import MotionFile
from ikmo.paths import shared_dir

TARGET_S = 5.0



def motion_196() -> tuple[MotionFile, str]:
    """A 196-frame motion with a trajectory target on every frame and three keyframes."""
    shared = shared_dir()
    path = shared / "reference" / "parity-public.npz" if shared else None
    if path is not None and path.is_file():
        with np.load(path) as z:
            joints = z["skate_joints"][0]
        source = "real motion 012314 (padded to 196 frames)"
    else:
        from tests.test_viewer_render import walking_joints

        joints = walking_joints(196, 3.0)
        source = "procedural walk (shared folder absent)"
    t = joints.shape[0]
    traj = joints[:, 0].copy()
    traj[:, 1] = 0.0
    keys = np.zeros(t, bool)
    keys[[60, 130, t - 1]] = True
    return (
        MotionFile(
            joints=joints,
            traj=traj,
            traj_mask=np.ones(t, bool),
            poses=joints,
            pose_mask=keys,
            text="benchmark",
        ),
        source,
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--size", default="1280x720")
    parser.add_argument("--video", action="store_true", help="also time a 196-frame MP4 (needs ffmpeg)")
    args = parser.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    binary = viewer.find_viewer()
    motion, source = motion_196()

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        src = motion.save(tmp / "motion.npz")

        def run(*extra: str) -> Callable[[], object]:
            cmd = [str(binary), "render", str(src), "--size", args.size, "--quiet", *extra]
            return lambda: subprocess.run(cmd, check=True)

        rows: list[tuple[str, float]] = [
            (
                "ikmo-viewer: onion figure (12 ghosts + keyframes)",
                median_time(run("-o", str(tmp / "a.png"), "--onion"), args.repeat),
            ),
            (
                "ikmo-viewer: onion figure, all 196 frames",
                median_time(run("-o", str(tmp / "b.png"), "--onion", "--frames", ":"), args.repeat),
            ),
            ("ikmo-viewer: solid keyframes only", median_time(run("-o", str(tmp / "c.png")), args.repeat)),
        ]
        try:
            from ikmo.render import render_motion_png
        except ImportError:
            render_motion_png = None
        if render_motion_png is not None:
            rows.append(
                (
                    "matplotlib (ikmo.render): onion figure",
                    median_time(
                        lambda: render_motion_png(motion, tmp / "m.png", onion=True, size=(w, h)), args.repeat
                    ),
                )
            )
        if args.video:
            rows.append(
                (
                    "ikmo-viewer: 196-frame MP4, onion trail",
                    median_time(run("--video", str(tmp / "v.mp4"), "--onion"), 1),
                )
            )

    mpl = next((t for name, t in rows if name.startswith("matplotlib")), None)
    table = Table(title=f"Headless figure rendering, {source}, {args.size}, median of {args.repeat}")
    for col in ("render", "wall time", "time / matplotlib figure", f"under {TARGET_S:.0f} s"):
        table.add_column(col)
    for name, t in rows:
        ratio = f"{t / mpl:.2f}x" if mpl else "n/a"
        table.add_row(
            name, f"{t:.2f} s", ratio, ("yes" if t < TARGET_S else "NO") if "figure" in name else ""
        )
    Console().print(table)


if __name__ == "__main__":
    main()
