"""A motion as one picture in the paper's figure style, with matplotlib (no GPU, no display).

Keyframe poses are drawn in purple, the other frames as grey ghosts that fade towards the start
(the earliest is the most transparent), the target trajectory as a green curve on the ground,
the generated root path as a dark dashed line, over a ground grid. ``ikmo generate --png`` uses
this when the Rust viewer is not built; the Blender add-on renders the same figure in 3D.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ikmo.errors import ShapeError
from ikmo.motion_file import MotionFile
from ikmo.skeleton import resolve
from ikmo.utils.atomic import atomic_path

KEYFRAME_RGB = (0.56, 0.27, 0.82)  # the paper's purple
GHOST_RGB = (0.42, 0.42, 0.45)
TRAJECTORY_RGB = (0.13, 0.66, 0.24)
ROOT_PATH_RGB = (0.15, 0.15, 0.2)
GRID_RGB = (0.82, 0.82, 0.84)
DEFAULT_GHOSTS = 16


def _to_plot(p: np.ndarray) -> np.ndarray:
    """Motion axes (Y up, faces +Z) -> matplotlib's (Z up), a proper rotation so nothing is mirrored."""
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def default_frames(motion: MotionFile, onion: bool = True, ghosts: int = DEFAULT_GHOSTS) -> list[int]:
    """Evenly spaced ghost frames (with the last) plus every keyframe; without onion: keyframes and the last frame."""
    t = motion.frames
    keys = [int(i) for i in np.flatnonzero(motion.pose_mask)]
    if onion:
        spaced = np.unique(np.round(np.linspace(0, t - 1, min(ghosts, t))).astype(int)).tolist()
    elif keys:
        spaced = [t - 1]
    else:
        spaced = sorted({0, (t - 1) // 2, t - 1})
    return sorted(set(spaced) | set(keys))


def _check_frames(frames: Sequence[int], t: int) -> list[int]:
    out = []
    for f in frames:
        if not isinstance(f, (int, np.integer)) or isinstance(f, bool):
            raise ShapeError(f"frames: expected frame indices (int), got {f!r}")
        if not -t <= int(f) < t:
            raise ShapeError(f"frames: index {f} is outside the motion's {t} frames")
        out.append(int(f) % t)
    if not out:
        raise ShapeError("frames: expected at least one frame to draw")
    return sorted(set(out))


def render_motion_png(
    motion: MotionFile,
    path: str | Path,
    *,
    frames: Sequence[int] | None = None,
    onion: bool = True,
    size: tuple[int, int] = (1280, 720),
    elevation: float = 22.0,
    azimuth: float = -60.0,
    title: str | None = None,
) -> Path:
    """Draw ``motion`` and write the PNG atomically to ``path``.

    ``frames`` picks the poses to draw (default: evenly spaced ghosts plus every keyframe);
    ``onion`` fades non-key frames with time (off: all drawn alike); ``size`` is in pixels.
    ``title`` defaults to the motion's text.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    if not isinstance(motion, MotionFile):
        raise ShapeError(f"motion: expected an ikmo.motion_file.MotionFile, got {type(motion).__name__}")
    if len(size) != 2 or min(int(size[0]), int(size[1])) < 16:
        raise ShapeError(f"size: expected (width, height) in pixels, each >= 16, got {size!r}")
    skel = resolve(motion.skeleton)
    scale = 1.0 / skel.units_per_metre
    joints = motion.joints.astype(np.float64) * scale
    t = motion.frames
    chosen = _check_frames(frames, t) if frames is not None else default_frames(motion, onion)
    keys = set(np.flatnonzero(motion.pose_mask).tolist())
    bones = np.array(skel.bones)
    head = [j for j, n in enumerate(skel.joint_names) if n == "head"]

    dpi = 100
    fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 0.94 if (title or motion.text) else 1), projection="3d", computed_zorder=False)
    ax.set_axis_off()
    ax.view_init(elev=elevation, azim=azimuth)

    # Extent: everything drawn, squared up so a metre is a metre along every axis.
    pts = [joints[chosen].reshape(-1, 3), joints[:, 0]]
    traj = motion.traj.astype(np.float64) * scale
    if motion.traj_mask.any():
        pts.append(traj[motion.traj_mask])
    allp = np.concatenate(pts)
    lo, hi = allp.min(0), allp.max(0)
    pad = 0.35
    lo[[0, 2]] -= pad
    hi[[0, 2]] += pad
    top = max(float(hi[1]), 1.0) + 0.1
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(-hi[2], -lo[2])
    ax.set_zlim(0.0, top)
    ax.set_box_aspect((hi[0] - lo[0], hi[2] - lo[2], top), zoom=1.45)  # a metre is a metre on every axis

    # Ground grid every 0.5 m (1 m when the scene is large).
    step = 0.5 if float((hi - lo)[[0, 2]].max()) < 8 else 1.0
    g0 = np.ceil(lo[[0, 2]] / step) * step
    g1 = np.floor(hi[[0, 2]] / step) * step
    xs = np.arange(g0[0], g1[0] + 1e-9, step)
    zs = np.arange(g0[1], g1[1] + 1e-9, step)
    grid = [[(x, 0, lo[2]), (x, 0, hi[2])] for x in xs] + [[(lo[0], 0, z), (hi[0], 0, z)] for z in zs]
    ax.add_collection3d(Line3DCollection(_to_plot(np.array(grid)), colors=[GRID_RGB], linewidths=0.6, zorder=0))

    # Target trajectory on the ground: lines through runs of consecutive targets, dots for lone ones.
    if motion.traj_mask.any():
        ground = traj.copy()
        ground[:, 1] = 0.0
        idx = np.flatnonzero(motion.traj_mask)
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        for run in runs:
            p = _to_plot(ground[run])
            if len(run) > 1:
                ax.plot(p[:, 0], p[:, 1], p[:, 2], color=TRAJECTORY_RGB, linewidth=3.0, zorder=1)
            else:
                ax.scatter(p[:, 0], p[:, 1], p[:, 2], color=TRAJECTORY_RGB, s=40, zorder=1, depthshade=False)

    # Generated root path on the ground.
    root = joints[:, 0].copy()
    root[:, 1] = 0.0
    rp = _to_plot(root)
    ax.plot(rp[:, 0], rp[:, 1], rp[:, 2], color=ROOT_PATH_RGB, linewidth=1.2, linestyle=(0, (4, 3)), zorder=2)

    # Poses, earliest first so later ones draw over them.
    for f in chosen:
        segs = _to_plot(joints[f][bones])  # [B, 2, 3]
        if f in keys:
            colour, alpha, width, z = KEYFRAME_RGB, 1.0, 3.2, 4
        else:
            alpha = 0.12 + 0.68 * (f / max(t - 1, 1)) if onion else 0.8
            colour, width, z = GHOST_RGB, 2.0, 3
        ax.add_collection3d(Line3DCollection(segs, colors=[(*colour, alpha)], linewidths=width, capstyle="round", zorder=z))
        if head:
            hp = _to_plot(joints[f, head])
            ax.scatter(hp[:, 0], hp[:, 1], hp[:, 2], color=[(*colour, alpha)], s=width * 14, zorder=z, depthshade=False)

    # Keyframe targets (the controls), thin and dotted, to judge how well they were met.
    for f in sorted(keys):
        segs = _to_plot(motion.poses[f].astype(np.float64)[bones] * scale)
        ax.add_collection3d(Line3DCollection(segs, colors=[(*KEYFRAME_RGB, 0.55)], linewidths=1.0, linestyles="dotted", zorder=5))

    text = title if title is not None else motion.text
    if text:
        fig.text(0.5, 0.985, "\n".join(textwrap.wrap(text, width=max(30, size[0] // 9))[:2]), ha="center", va="top", fontsize=11, color="0.2")

    path = Path(path)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, facecolor="white")
    return path
