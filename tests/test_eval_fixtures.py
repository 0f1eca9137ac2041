"""Fixtures for the evaluation tests: a synthetic HumanML3D-layout dataset whose captions say
what the motion does (walk forward/backward, run, jump, wave, squat, ...), so an evaluator
can learn to match them, and tiny checkpoints (base, IKMo ControlNet, single-mechanism and
no-rotation variants) trained on it in seconds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ikmo import kinematics
from ikmo.skeleton import HUMANML3D

# caption → (root velocity xz in m/s [forward = +z], swing Hz, leg swing rad, arm action, vertical action, turn rad)
CLASSES: dict[str, tuple[tuple[float, float], float, float, str, str, float]] = {
    "a person walks forward": ((0.0, 1.2), 1.8, 0.45, "swing", "", 0.0),
    "a person walks backward slowly": ((0.0, -0.6), 1.2, 0.35, "swing", "", 0.0),
    "a person runs forward fast": ((0.0, 3.0), 3.0, 0.9, "swing", "", 0.0),
    "a person jumps up and down": ((0.0, 0.0), 1.5, 0.0, "up", "jump", 0.0),
    "a person waves the right hand": ((0.0, 0.0), 2.0, 0.0, "wave_right", "", 0.0),
    "a person waves the left hand": ((0.0, 0.0), 2.0, 0.0, "wave_left", "", 0.0),
    "a person raises both arms": ((0.0, 0.0), 0.5, 0.0, "raise", "", 0.0),
    "a person squats down": ((0.0, 0.0), 0.5, 0.0, "", "squat", 0.0),
    "a person walks to the left": ((1.0, 0.0), 1.6, 0.3, "", "", 0.0),
    "a person turns around in place": ((0.0, 0.0), 1.0, 0.15, "", "", np.pi),
    "a person kicks with the right leg": ((0.0, 0.0), 1.0, 0.0, "", "kick", 0.0),
    "a person stands still": ((0.0, 0.0), 0.5, 0.0, "", "", 0.0),
}


def class_motion(caption: str, frames: int, rng: np.random.Generator) -> np.ndarray:
    """Joints ``[frames, 22, 3]`` (metres, 20 fps) of one motion of the class ``caption``."""
    vel, hz, leg, arm, vert, turn = CLASSES[caption]
    skel = HUMANML3D
    offsets = skel.target_offsets.astype(np.float64)
    t = np.arange(frames) / 20.0
    speed = rng.uniform(0.8, 1.2)
    hz = hz * rng.uniform(0.85, 1.15)
    phase = rng.uniform(0, 2 * np.pi)
    s = np.sin(2 * np.pi * hz * t + phase)
    rot = np.zeros((frames, skel.n_joints, 3))
    rot += rng.normal(0, 0.03, size=(1, skel.n_joints, 3))  # a personal posture
    rot[:, 4, 0], rot[:, 5, 0] = leg * s, -leg * s  # thighs swing about x
    rot[:, 7, 0] = rot[:, 8, 0] = 0.3 * leg * (1 + s)  # knees
    ramp = np.clip(t / max(t[-1], 1e-6) * 1.5, 0, 1)
    if arm == "swing":
        rot[:, 18, 0], rot[:, 19, 0] = -0.6 * leg * s, 0.6 * leg * s
    elif arm == "up":
        rot[:, 18, 2], rot[:, 19, 2] = -1.2 * (0.5 + 0.5 * s), 1.2 * (0.5 + 0.5 * s)
    elif arm == "wave_right":
        rot[:, 19, 2] = 2.4 * ramp
        rot[:, 21, 2] = 0.6 * s
    elif arm == "wave_left":
        rot[:, 18, 2] = -2.4 * ramp
        rot[:, 20, 2] = -0.6 * s
    elif arm == "raise":
        rot[:, 18, 2], rot[:, 19, 2] = -2.8 * ramp, 2.8 * ramp
    height = np.full(frames, 0.93)
    if vert == "jump":
        height = height + 0.3 * np.clip(s, 0, None)
        rot[:, 7, 0] = rot[:, 8, 0] = 0.4 * np.clip(-s, 0, None)
    elif vert == "squat":
        depth = 0.5 * (0.5 - 0.5 * np.cos(2 * np.pi * 0.5 * t * speed))
        height = height - 0.35 * depth / 0.5
        rot[:, 4, 0] = rot[:, 5, 0] = -1.2 * depth / 0.5
        rot[:, 7, 0] = rot[:, 8, 0] = 1.6 * depth / 0.5
    elif vert == "kick":
        rot[:, 5, 0] = -1.3 * np.clip(s, 0, None)
    heading = rng.uniform(-np.pi, np.pi) + turn * ramp
    root_rot = Rotation.from_euler("y", heading[:, None])
    step = root_rot.apply(np.column_stack([vel[0] * speed * np.ones(frames), np.zeros(frames), vel[1] * speed * np.ones(frames)]))
    root = np.cumsum(step / 20.0, axis=0)
    root[:, 1] = height
    joints = np.zeros((frames, skel.n_joints, 3))
    world: list[Rotation | None] = [None] * skel.n_joints
    world[0] = root_rot
    joints[:, 0] = root
    for child, parent in enumerate(skel.parents):
        if parent < 0:
            continue
        world[child] = world[parent] * Rotation.from_rotvec(rot[:, child])
        joints[:, child] = joints[:, parent] + world[child].apply(offsets[child])
    return joints.astype(np.float32)


def make_class_dataset(root: Path, per_class: int = 8, frames: tuple[int, int] = (48, 80), seed: int = 0) -> Path:
    """A HumanML3D-style folder of class motions; ids interleave the classes, splits 70/10/20 %."""
    rng = np.random.default_rng(seed)
    (root / "new_joint_vecs").mkdir(parents=True, exist_ok=True)
    (root / "texts").mkdir(parents=True, exist_ok=True)
    feats, ids = [], []
    captions = list(CLASSES)
    for k in range(per_class):
        for c, cap in enumerate(captions):
            name = f"{k:03d}{c:02d}"
            n = int(rng.integers(frames[0], frames[1] + 1))
            f = kinematics.features_from_joints(class_motion(cap, n + 1, rng))
            feats.append(f)
            np.save(root / "new_joint_vecs" / f"{name}.npy", f)
            (root / "texts" / f"{name}.txt").write_text(f"{cap}##0.0#0.0\n")  # no tokens: the tokenizer makes them
            ids.append(name)
    allf = np.concatenate(feats)
    np.save(root / "Mean.npy", allf.mean(0).astype(np.float32))
    np.save(root / "Std.npy", (allf.std(0) + 1e-2).astype(np.float32))
    n = len(ids)
    a, b = int(0.7 * n), int(0.8 * n)
    (root / "train.txt").write_text("\n".join(ids[:a]) + "\n")
    (root / "val.txt").write_text("\n".join(ids[a:b]) + "\n")
    (root / "test.txt").write_text("\n".join(ids[b:]) + "\n")
    (root / "all.txt").write_text("\n".join(ids) + "\n")
    return root


def train_tiny_models(data: Path, out: Path, steps: int = 6) -> Path:
    """A tiny IKMo checkpoint with the ``single`` and ``no-rotation`` variants stored beside it."""
    from ikmo.model.checkpoint import Checkpoint
    from ikmo.train import load_train_config, train

    def cfg(name: str, **kw):
        base = dict(task="base", data=str(data), out=str(out / name), preset="tiny", steps=steps, batch_size=8,
                    num_workers=0, save_every=steps, log_every=steps, warmup=2)
        base.update(kw)
        return load_train_config(None, **base)

    base = train(cfg("base"), progress=False)
    dual = train(cfg("dual", task="control", base=str(base.final)), progress=False)
    single = train(cfg("single", task="control", base=str(base.final), control={"mode": "single"}), progress=False)
    norot = train(cfg("norot", task="control", base=str(base.final), control={"pose_rotation_deg": 0.0}), progress=False)
    main = Checkpoint.load(dual.final)
    main.add_variant(dual.final, "single", Checkpoint.load(single.final))
    main.add_variant(dual.final, "no-rotation", Checkpoint.load(norot.final))
    return dual.final


def test_class_motions_differ_by_caption() -> None:
    rng = np.random.default_rng(1)
    walk = class_motion("a person walks forward", 60, rng)
    still = class_motion("a person stands still", 60, rng)
    assert np.linalg.norm(walk[-1, 0, [0, 2]] - walk[0, 0, [0, 2]]) > 2.0
    assert np.linalg.norm(still[-1, 0, [0, 2]] - still[0, 0, [0, 2]]) < 0.05
    raise_ = class_motion("a person raises both arms", 60, rng)
    assert raise_[-1, 20, 1] > raise_[-1, 0, 1] + 0.3  # the left wrist ends above the pelvis
