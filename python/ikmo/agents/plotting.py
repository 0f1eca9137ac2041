"""Pictures of what the planner made: keyframe poses beside their images, and the path from above."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ikmo.skeleton import HUMANML3D
from ikmo.utils.atomic import atomic_path

if TYPE_CHECKING:
    from ikmo.agents.estimators import PoseEstimate
    from ikmo.spec import MotionSpec

_LEFT, _RIGHT, _MID = "#d62728", "#1f77b4", "#444444"


def _colour(child: int) -> str:
    name = HUMANML3D.joint_names[child]
    return _LEFT if name.startswith("left") else _RIGHT if name.startswith("right") else _MID


def draw_pose(ax: Any, pose: np.ndarray, view: str = "front", guessed: Sequence[str] = ()) -> None:
    """Stick figure of a ``[22, 3]`` pose; left side red, right side blue, guessed joints hollow.

    ``view``: ``front`` (looking at a body that faces +Z: +X, its left, appears on the right),
    ``side`` (from the body's right: +Z to the right) or ``top`` (from above, +Z up the page).
    """
    axes = {"front": (0, 1), "side": (2, 1), "top": (0, 2)}[view]
    p = np.asarray(pose, dtype=np.float64)
    x, y = p[:, axes[0]], p[:, axes[1]]
    if view == "front":
        x = x.copy()  # viewer faces the body: its left (+X) shows on the viewer's right
    for parent, child in HUMANML3D.bones:
        ax.plot([x[parent], x[child]], [y[parent], y[child]], color=_colour(child), lw=2.5, solid_capstyle="round")
    hollow = [HUMANML3D.joint_names.index(g) for g in guessed]
    solid = [j for j in range(len(p)) if j not in hollow]
    ax.scatter(x[solid], y[solid], s=12, color="k", zorder=3)
    if hollow:
        ax.scatter(x[hollow], y[hollow], s=40, facecolors="none", edgecolors="orange", zorder=4, label="guessed")
    if view in ("front", "side"):
        ax.axhline(0, color="#999999", lw=1)
    ax.set_aspect("equal")
    ax.set_title(view, fontsize=9)
    ax.tick_params(labelsize=7)


def plot_estimates(estimates: Sequence[PoseEstimate], images: Sequence[Any], path: str | Path) -> Path:
    """One row per estimate: the image with MediaPipe's 2D landmarks, then front and side views."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ikmo.agents.estimators import load_image

    n = len(estimates)
    fig, axs = plt.subplots(n, 3, figsize=(10, 3.6 * n), squeeze=False)
    for row, (est, image) in enumerate(zip(estimates, images, strict=True)):
        rgb, _ = load_image(image)
        ax = axs[row, 0]
        ax.imshow(rgb)
        if est.image_points is not None:
            h, w = rgb.shape[:2]
            pts = est.image_points
            vis = pts[:, 2] >= 0.5
            ax.scatter(pts[vis, 0] * w, pts[vis, 1] * h, s=8, c="lime")
            ax.scatter(pts[~vis, 0] * w, pts[~vis, 1] * h, s=8, c="orange")
        ax.set_title(Path(est.source).name + (f"  ({est.people} people)" if est.people > 1 else ""), fontsize=9)
        ax.axis("off")
        draw_pose(axs[row, 1], est.pose, "front", est.guessed_joints)
        draw_pose(axs[row, 2], est.pose, "side", est.guessed_joints)
        axs[row, 1].set_title(f"front (upright fix {est.upright_correction_deg:.0f}°)", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return Path(path)


def plot_spec(spec: MotionSpec, path: str | Path) -> Path:
    """The path from above with keyframe poses drawn at their frames, and each keyframe's front view."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts, mask, _ = spec.trajectory_arrays()
    n = len(spec.keyframes)
    fig, axs = plt.subplots(1, 1 + max(n, 1), figsize=(4 + 2.6 * max(n, 1), 4), squeeze=False)
    ax = axs[0, 0]
    if mask.any():
        sc = ax.scatter(pts[mask, 0], pts[mask, 2], c=np.flatnonzero(mask), s=6, cmap="viridis")
        fig.colorbar(sc, ax=ax, label="frame")
    for kf in spec.keyframes:
        draw_pose(ax, kf.array(), "top")
        ax.annotate(str(kf.frame), kf.array()[0, [0, 2]], fontsize=8)
    ax.set_title("path from above (x →, z ↑)", fontsize=9)
    from ikmo.agents.geometry import set_facing

    for i, kf in enumerate(spec.keyframes):
        a = axs[0, 1 + i]
        draw_pose(a, set_facing(kf.array().astype(np.float64), 0.0), "front", kf.guessed_joints)
        a.set_title(f"frame {kf.frame}: {(kf.description or '')[:40]}", fontsize=8)
    if not spec.keyframes:
        axs[0, 1].axis("off")
    fig.suptitle(spec.prompt[:100], fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return Path(path)
