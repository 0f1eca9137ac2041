"""``ikmo edit``: a span of a motion regenerated, the rest held exactly; ``--fill`` in-betweening;
bad input refused with nothing written. Checked on the written files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ikmo.cli import app
from ikmo.motion_file import MotionFile

from .kin_fixtures import bone_variation

SPAN = (60, 120)


def boundary_speed(joints: np.ndarray, frame: int, half: int = 2) -> float:
    """Mean joint speed (m/frame) over the frames ``frame - half .. frame + half`` around a boundary."""
    steps = np.linalg.norm(np.diff(joints[frame - half - 1 : frame + half], axis=0), axis=-1)
    return float(steps.mean())




@pytest.fixture(scope="module")
def walk(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("walk") / "walk.npz"
    res = CliRunner().invoke(app, ["generate", "--quiet", "--text", "a person walks forward", "--trajectory", "line:length=4", "--length", "196", "-o", str(out)])
    assert res.exit_code == 0, res.output
    return out


@pytest.fixture(scope="module")
def edited(walk: Path) -> tuple[MotionFile, MotionFile]:
    out = walk.with_name("edited.npz")
    res = CliRunner().invoke(app, ["edit", str(walk), "-o", str(out), "--span", f"{SPAN[0]}:{SPAN[1]}", "--quiet",
                                   "--text", "a person waves both arms while walking"])  # fmt: skip
    assert res.exit_code == 0, res.output
    return MotionFile.load(walk), MotionFile.load(out)


def test_frames_outside_the_span_are_the_input_and_the_span_is_new(edited) -> None:
    before, after = edited
    held = np.ones(len(before.joints), bool)
    held[SPAN[0] : SPAN[1]] = False
    assert after.joints.shape == before.joints.shape
    assert np.abs(after.joints[held] - before.joints[held]).max() <= 1e-3
    assert np.abs(after.joints[~held] - before.joints[~held]).max() > 0.05  # the span was regenerated
    assert after.text == "a person waves both arms while walking"
    assert after.meta["edit"]["span"] == list(SPAN)
    assert bone_variation(after.joints) < 0.01


def test_the_span_joins_the_held_frames_at_their_own_speed(edited) -> None:
    before, after = edited
    for frame in SPAN:
        ratio = boundary_speed(after.joints, frame) / boundary_speed(before.joints, frame)
        assert 0.8 <= ratio <= 1.2, (frame, ratio)


def test_the_api_holds_the_frames_outside_the_span(walk: Path) -> None:
    from ikmo.pipeline import GenerationOptions, IKMoPipeline

    motion = MotionFile.load(walk)
    out = IKMoPipeline.from_pretrained().edit(motion, span=(150, 196), text="a person stops and stands",
                                              options=GenerationOptions(steps=20))  # fmt: skip
    assert np.abs(out.joints[:150] - motion.joints[:150]).max() <= 1e-3
    assert boundary_speed(out.joints, 150) / boundary_speed(motion.joints, 150) == pytest.approx(1.0, abs=0.2)


def test_fill_keeps_every_tenth_frame_and_regenerates_the_rest(shared: Path, tmp_path: Path) -> None:
    src = shared / "reference" / "humanml3d" / "new_joints" / "012314.npy"
    if not src.is_file():
        pytest.skip(f"needs {src}")
    joints = np.load(src).astype(np.float32)
    MotionFile(joints=joints, text="a person serves in tennis").save(tmp_path / "real.npz")
    res = CliRunner().invoke(app, ["edit", str(tmp_path / "real.npz"), "-o", str(tmp_path / "filled.npz"), "--fill", "10",
                                   "--quiet", "--steps", "20"])  # fmt: skip
    assert res.exit_code == 0, res.output
    filled = MotionFile.load(tmp_path / "filled.npz")
    kept = np.r_[np.arange(0, len(joints), 10), len(joints) - 1]
    assert np.abs(filled.joints[kept] - joints[kept]).max() <= 1e-3
    between = np.setdiff1d(np.arange(len(joints)), kept)
    assert np.isfinite(filled.joints).all()
    # Close to the real motion between the kept frames: the same order as interpolating them.
    interpolated = np.stack([np.stack([np.interp(np.arange(len(joints)), kept, joints[kept, j, k]) for k in range(3)], -1)
                             for j in range(joints.shape[1])], 1)  # fmt: skip
    ours = np.linalg.norm(filled.joints[between] - joints[between], axis=-1).mean()
    lerp = np.linalg.norm(interpolated[between] - joints[between], axis=-1).mean()
    assert ours < 3 * lerp + 0.02, (ours, lerp)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--span", "150:260"], "must lie inside the motion's 196 frames"),
        (["--span", "90:60"], "must lie inside"),
        (["--span", "0:196"], "is the whole motion"),
        (["--span", "sixty"], "expected START:STOP"),
        (["--span", "40:80", "--fill", "10"], "not both"),
        ([], "give a span"),
    ],
)
def test_bad_spans_are_refused_and_nothing_is_written(walk: Path, tmp_path: Path, args, message) -> None:
    out = tmp_path / "out.npz"
    res = CliRunner().invoke(app, ["edit", str(walk), "-o", str(out), "--quiet", *args])
    assert res.exit_code == 2, res.output
    assert message in res.output.replace("\n", " "), res.output
    assert not out.exists()


def test_a_motion_of_another_skeleton_or_a_missing_file_is_refused(tmp_path: Path) -> None:
    MotionFile(joints=np.zeros((40, 21, 3), np.float32) + np.arange(21)[None, :, None] * 10.0, skeleton="kit", fps=12.5).save(tmp_path / "kit.npz")
    for src, message in ((tmp_path / "kit.npz", "a kit motion, but the model generates humanml3d"), (tmp_path / "nope.npz", "no such motion file")):
        res = CliRunner().invoke(app, ["edit", str(src), "-o", str(tmp_path / "out.npz"), "--span", "10:20", "--quiet"])
        assert res.exit_code == 2 and message in res.output.replace("\n", " "), res.output
        assert not (tmp_path / "out.npz").exists()


@pytest.fixture(scope="module")
def take(tmp_path_factory) -> Path:
    """A 6 s, 30 fps walk in centimetres, Z up, mixed Euler orders, with a finger joint the
    HumanML3D map does not use: a hierarchy that is not ours in every way an exporter varies."""
    from scipy.spatial.transform import Rotation

    from tests.fixtures_data import synth

    root, local = synth.walk(6.0, 30)
    n = len(root)
    quats = np.concatenate([local.as_quat().reshape(n, 22, 4),
                            Rotation.from_rotvec(np.stack([np.zeros(n), np.zeros(n), 0.4 * np.sin(np.arange(n) / 5)], -1))
                            .as_quat()[:, None]], axis=1)  # fmt: skip
    text = synth.bvh_text(root, Rotation.from_quat(quats.reshape(-1, 4)), 30, names=(*synth.NAMES, "LeftHandIndex1"),
                          offsets=np.vstack([synth.REST, [0.08, 0.0, 0.0]]), parents=(*synth.PARENTS, 20), scale=100.0,
                          up="z", orders=["ZXY", "XYZ", "YZX", "ZYX"] * 5 + ["ZXY"] * 3, position_channels=(3,))
    return synth.write(tmp_path_factory.mktemp("take") / "take.bvh", text)


def _take_positions(path: Path) -> np.ndarray:
    from ikmo.edit_bvh import _clip_rotations, _forward, read_take

    clip = read_take(path).clip
    return _forward(clip, _clip_rotations(clip), clip.translations)[0]


def test_a_bvh_edit_is_written_on_the_input_hierarchy_and_frame_rate(take: Path, tmp_path: Path) -> None:
    from ikmo.data.converter import load_joints
    from ikmo.edit import regenerated_frames
    from ikmo.edit_bvh import changed_source_frames, read_take, write_edited_bvh
    from ikmo.edit_cli import load_input
    from ikmo.pipeline import GenerationOptions, IKMoPipeline

    span = (40, 80)
    motion = load_input(take)
    edited = IKMoPipeline.from_pretrained().edit(motion, span=span, text="a person jumps", options=GenerationOptions(steps=20))
    out = tmp_path / "edited.bvh"
    regenerated = regenerated_frames(len(motion.joints), span)
    info = write_edited_bvh(take, edited.joints, regenerated, out)
    before, after = read_take(take), read_take(out)
    assert after.header == before.header  # the hierarchy, frame count and frame time, as they were
    assert info["source_fps"] == 30.0 and info["source_frames"] == before.clip.frames
    changed = changed_source_frames(regenerated, 30.0, before.clip.frames)
    assert changed.min() == 40 * 3 // 2 - 1 and changed.max() == 80 * 3 // 2 - 1  # 30 fps frames touching 40..79 at 20 fps
    held = np.setdiff1d(np.arange(before.clip.frames), changed)
    assert [after.frame_lines[f] for f in held] == [before.frame_lines[f] for f in held]
    p0, p1 = _take_positions(take), _take_positions(out)
    assert np.abs(p1[held] - p0[held]).max() * 0.01 <= 1e-3  # every joint of the file (cm), the finger too
    # Inside the span the take now does what the edit does: its 22 joints, read back by the
    # converter, are the edit's to centimetres, and the unmapped finger rides on its hand.
    back = load_joints(out).joints
    err = np.linalg.norm(back[span[0] : span[1]] - edited.joints[span[0] : span[1]], axis=-1)
    assert err.mean() < 0.01 and err.max() < 0.04, (err.mean(), err.max())
    assert np.linalg.norm(back[span[0] : span[1]] - motion.joints[span[0] : span[1]], axis=-1).max() > 0.05
    def finger(p: np.ndarray) -> np.ndarray:
        return np.linalg.norm(p[changed, 22] - p[changed, 20], axis=-1)

    assert np.allclose(finger(p1), finger(p0), rtol=1e-6)


def test_the_cli_writes_a_bvh_edit_back_and_refuses_a_bvh_for_another_input(take: Path, walk: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.bvh"
    res = CliRunner().invoke(app, ["edit", str(take), "-o", str(out), "--span", "30:60", "--steps", "5", "--quiet"])
    assert res.exit_code == 0, res.output
    assert out.read_text().split("MOTION")[0] == take.read_text().split("MOTION")[0]
    bad = tmp_path / "bad.bvh"
    res = CliRunner().invoke(app, ["edit", str(walk), "-o", str(bad), "--span", "30:60", "--quiet"])
    assert res.exit_code == 2 and "the input must be a .bvh" in res.output.replace("\n", " "), res.output
    assert not bad.exists()


def test_fill_puts_the_pelvis_on_a_smooth_path_through_the_kept_frames() -> None:
    from ikmo.agents.geometry import neutral_pose
    from ikmo.edit import fill_spec

    t = np.arange(41)
    joints = np.repeat(neutral_pose()[None], len(t), axis=0)
    joints[:, :, 2] += 0.06 * t[:, None] + 0.2 * np.sin(t / 8.0)[:, None]  # walking forward, unevenly
    spec = fill_spec(joints, 10, "a person walks")
    points, mask, _ = spec.trajectory_arrays()
    assert np.flatnonzero(mask).tolist() == [0, 5, 10, 15, 20, 25, 30, 35, 40]
    assert np.allclose(points[[0, 10, 20, 30, 40]], joints[[0, 10, 20, 30, 40], 0], atol=1e-5)  # the kept frames exactly
    z = points[mask, 2]
    assert np.all(np.diff(z) > 0)  # between them, a monotone path (PCHIP does not overshoot)
    assert [kf.frame for kf in spec.keyframes] == [0, 10, 20, 30, 40]


def test_a_bvh_write_back_keeps_the_files_bytes_and_curves(take: Path, tmp_path: Path) -> None:
    """No model: the take's own joints written back over a span. A CRLF file stays CRLF, the
    header's bytes are the input's, and no angle curve jumps where the span begins."""
    import numpy as np

    from ikmo.data.converter import load_joints
    from ikmo.edit import regenerated_frames
    from ikmo.edit_bvh import nearest_euler, read_take, write_edited_bvh

    crlf = tmp_path / "crlf.bvh"
    crlf.write_bytes(take.read_bytes().replace(b"\n", b"\r\n"))
    joints = load_joints(crlf).joints
    out = tmp_path / "out.bvh"
    write_edited_bvh(crlf, joints, regenerated_frames(len(joints), (30, 60)), out)
    raw_in, raw_out = crlf.read_bytes(), out.read_bytes()
    assert raw_out.split(b"MOTION")[0] == raw_in.split(b"MOTION")[0] and b"\r\n" in raw_out and b"\n\n" not in raw_out
    before, after = read_take(crlf), read_take(out)
    # The take's own motion written back: each joint's local rotation within a few degrees (the
    # 20 fps joints are interpolated to 30 fps), and no curve steps further than the input's do.
    dot = np.abs((before.clip.rotations * after.clip.rotations).sum(-1)).clip(0, 1)
    assert np.degrees(2 * np.arccos(dot)).max() < 8.0
    assert np.abs(np.diff(after.values, axis=0)).max() <= 2 * np.abs(np.diff(before.values, axis=0)).max()
    from scipy.spatial.transform import Rotation

    r = Rotation.from_euler("ZYX", [[0.0, 120.0, 0.0]], degrees=True)  # scipy says (180, 60, 180)
    assert np.allclose(nearest_euler(r, "ZYX", np.array([[1.0, 118.0, -1.0]])), [[0.0, 120.0, 0.0]], atol=1e-6)
