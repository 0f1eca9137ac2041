"""Pictures of motions for checking conversions by eye (matplotlib, no display needed).

A sheet shows a filmstrip of poses over time from the front (looking at the body's +Z face)
and from the side, and the pelvis path and feet seen from above. Left limbs are red, right
limbs blue, so swapped sides stand out.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ikmo.data.retarget import PARENTS, J

_LEFT = {i for n, i in J.items() if n.startswith("left_")}
_RIGHT = {i for n, i in J.items() if n.startswith("right_")}


def _colour(child: int) -> str:
    return "tab:red" if child in _LEFT else "tab:blue" if child in _RIGHT else "0.25"


def _draw(ax, pose: np.ndarray, h: int, v: int, dx: float, alpha: float = 1.0) -> None:
    for child, parent in enumerate(PARENTS):
        if parent < 0:
            continue
        ax.plot(
            [pose[parent, h] + dx, pose[child, h] + dx],
            [pose[parent, v], pose[child, v]],
            color=_colour(child),
            lw=2,
            alpha=alpha,
            solid_capstyle="round",
        )


def plot_joints(
    joints: np.ndarray,
    path: str | os.PathLike[str],
    *,
    title: str = "",
    fps: float = 20.0,
    n_poses: int = 8,
) -> Path:
    """Save a sheet for global joints ``[T, 22, 3]`` (metres, Y up) as a PNG; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ikmo.utils.atomic import atomic_path

    j = np.asarray(joints, dtype=np.float64)
    t = len(j)
    frames = np.linspace(0, t - 1, min(n_poses, t)).round().astype(int)
    fig = plt.figure(figsize=(16, 9))
    grid = fig.add_gridspec(2, 3, height_ratios=[1, 1], width_ratios=[1.4, 1.4, 1])
    spacing = 0.9
    for row, (h, label) in enumerate(((0, "front (x →, facing the viewer at frame 0)"), (2, "side (z →)"))):
        ax = fig.add_subplot(grid[row, 0:2])
        for k, f in enumerate(frames):
            pose = j[f] - np.array([j[f, 0, 0], 0.0, j[f, 0, 2]])
            _draw(ax, pose, h, 1, k * spacing)
            ax.text(k * spacing, -0.12, f"{f / fps:.1f}s", ha="center", fontsize=8)
        ax.axhline(0.0, color="0.7", lw=0.8)
        ax.set_aspect("equal")
        ax.set_ylim(-0.2, max(2.0, float(j[..., 1].max()) + 0.1))
        ax.set_title(label, fontsize=10)
        ax.set_xticks([])
    ax = fig.add_subplot(grid[:, 2])
    ax.plot(j[:, 0, 0], j[:, 0, 2], color="0.3", lw=1.5, label="pelvis")
    ax.plot(j[:, J["left_foot"], 0], j[:, J["left_foot"], 2], color="tab:red", lw=0.8, label="left foot")
    ax.plot(j[:, J["right_foot"], 0], j[:, J["right_foot"], 2], color="tab:blue", lw=0.8, label="right foot")
    ax.scatter(j[0, 0, 0], j[0, 0, 2], color="green", zorder=3, label="start")
    for f in frames:
        _draw(ax, j[f], 0, 2, 0.0, alpha=0.35)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_title("from above", fontsize=10)
    ax.legend(fontsize=8, loc="best")
    fig.suptitle(f"{title}  ({t} frames, {t / fps:.1f} s)", fontsize=11)
    fig.tight_layout()
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=80)
    plt.close(fig)
    return out


def plot_clip(root: str | os.PathLike[str], clip_id: str, path: str | os.PathLike[str]) -> Path:
    """Decode a converted clip's features (``new_joint_vecs/<id>.npy``) and draw them."""
    from ikmo import kinematics
    from ikmo.data import layout
    from ikmo.data.texts import read_captions

    folder = Path(root)
    feats = np.load(folder / layout.MOTION_DIR / f"{clip_id}.npy", allow_pickle=False)
    caption = ""
    tpath = folder / layout.TEXT_DIR / f"{clip_id}.txt"
    if tpath.is_file():
        caption = read_captions(tpath)[0].text
    return plot_joints(np.asarray(kinematics.recover_joints(feats)), path, title=f"{clip_id}: {caption}")
