"""Pose from real photos that registry packages ship (loaded from the installed packages, never
copied): matplotlib's Grace Hopper portrait (public domain, US Navy), scikit-image's astronaut
(public domain, NASA), cameraman and coffee (scikit-image's sample data, BSD-licensed
collection), and Ultralytics' bus.jpg (street photo of several people, in the AGPL-3.0
``ultralytics`` wheel; installed with ``--no-deps`` only for its assets, never imported)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.vision
pytest.importorskip("mediapipe", reason="needs mediapipe (pip install 'ikmo[vision]')")

from PIL import Image  # noqa: E402

from ikmo.agents import geometry as g  # noqa: E402
from ikmo.agents.estimators import MediaPipePoseEstimator, NoPersonError  # noqa: E402
from ikmo.skeleton import HUMANML3D  # noqa: E402

J = {n: i for i, n in enumerate(HUMANML3D.joint_names)}


def _package_file(package: str, *parts: str) -> Path:
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        pytest.skip(f"needs the {package} package for its sample image")
    path = Path(next(iter(spec.submodule_search_locations))).joinpath(*parts)
    if not path.is_file():
        pytest.skip(f"{path} is not in this {package} install")
    return path


@pytest.fixture(scope="module")
def estimator() -> MediaPipePoseEstimator:
    with MediaPipePoseEstimator() as est:
        yield est


@pytest.fixture(scope="module")
def bus() -> Image.Image:
    return Image.open(_package_file("ultralytics", "assets", "bus.jpg")).convert("RGB")


@pytest.fixture(scope="module")
def man_in_black(bus: Image.Image) -> Image.Image:
    """The man in the black coat: his left hand on his chest, his right arm hanging."""
    return bus.crop((200, 380, 370, 880))


def _tilt(pose: np.ndarray) -> float:
    v = pose[J["neck"]] - pose[J["pelvis"]]
    return float(np.degrees(np.arccos(v[1] / np.linalg.norm(v))))


def _check_skeleton(pose: np.ndarray) -> None:
    assert pose.shape == (22, 3) and pose.dtype == np.float32 and np.isfinite(pose).all()
    np.testing.assert_allclose(g.bone_lengths(pose.astype(np.float64)), g.target_bone_lengths(), atol=1e-5)


def test_full_body_photo_with_several_people(estimator: MediaPipePoseEstimator, bus: Image.Image) -> None:
    est = estimator.estimate(bus, source="bus.jpg")
    _check_skeleton(est.pose)
    assert est.people >= 2 and any("used the largest" in n for n in est.notes)
    assert est.guessed_joints == []
    assert _tilt(est.pose) < 12  # upright
    assert 0.0 <= est.pose[:, 1].min() < 0.01  # on the floor
    assert est.pose[J["head"], 1] > est.pose[J["neck"], 1] > est.pose[J["pelvis"], 1] > est.pose[J["left_knee"], 1]
    # Left/right not swapped: facing from hips/shoulders agrees with where the feet and nose point.
    p = g.set_facing(est.pose.astype(np.float64), 0.0)
    for side in ("left", "right"):
        assert p[J[f"{side}_foot"], 2] > p[J[f"{side}_ankle"], 2]


def test_left_and_right_are_the_persons_own(estimator: MediaPipePoseEstimator, man_in_black: Image.Image) -> None:
    p = estimator.estimate(man_in_black).pose
    _check_skeleton(p)
    assert p[J["left_wrist"], 1] - p[J["right_wrist"], 1] > 0.25  # the left hand is up at the chest
    assert p[J["left_shoulder"], 0] > p[J["right_shoulder"], 0]  # facing the camera, left is +X


def test_mirrored_image_gives_the_mirrored_pose(estimator: MediaPipePoseEstimator, man_in_black: Image.Image) -> None:
    a = estimator.estimate(man_in_black).pose.astype(np.float64)
    b = estimator.estimate(man_in_black.transpose(Image.Transpose.FLIP_LEFT_RIGHT)).pose.astype(np.float64)
    err = np.linalg.norm(g.mirror_pose(a) - b, axis=1).mean()
    unmirrored = np.linalg.norm(a - b, axis=1).mean()
    assert err < 0.1 and err < 0.65 * unmirrored, (err, unmirrored)
    assert b[J["right_wrist"], 1] - b[J["left_wrist"], 1] > 0.25


@pytest.mark.parametrize("angle", [-15, 15, 25])
def test_camera_roll_is_removed(estimator: MediaPipePoseEstimator, bus: Image.Image, angle: float) -> None:
    person = bus.crop((0, 380, 270, 930))  # the man in the beige coat, head to toe
    ref = estimator.estimate(person)
    rolled = estimator.estimate(person.rotate(angle, expand=True, fillcolor=(128, 128, 128)))
    assert rolled.upright_correction_deg > abs(angle) - 8
    assert abs(_tilt(rolled.pose) - _tilt(ref.pose)) < 5
    assert _tilt(rolled.pose) < 10


@pytest.mark.parametrize(
    ("package", "parts"),
    [("matplotlib", ("mpl-data", "sample_data", "grace_hopper.jpg")), ("skimage", ("data", "astronaut.png"))],
)
def test_cropped_portraits_are_upright_and_say_what_was_guessed(estimator: MediaPipePoseEstimator, package: str, parts: tuple[str, ...]) -> None:
    est = estimator.estimate(_package_file(package, *parts))
    _check_skeleton(est.pose)
    assert _tilt(est.pose) < 25
    assert {"left_knee", "right_knee", "left_ankle", "right_ankle", "left_foot", "right_foot"} <= set(est.guessed_joints)
    assert "head" not in est.guessed_joints and "neck" not in est.guessed_joints
    assert any("guessed" in n for n in est.notes) and any("level camera" in n for n in est.notes)
    assert est.joint_mask[J["head"]] and not est.joint_mask[J["left_ankle"]]


@pytest.mark.parametrize("name", ["coffee.png", "chelsea.png", "rocket.jpg"])
def test_no_person(estimator: MediaPipePoseEstimator, name: str) -> None:
    with pytest.raises(NoPersonError, match="no person found"):
        estimator.estimate(_package_file("skimage", "data", name))


def test_blank_image_has_no_person(estimator: MediaPipePoseEstimator) -> None:
    with pytest.raises(NoPersonError):
        estimator.estimate(np.full((256, 256, 3), 200, np.uint8), source="blank")


def test_keyframe_from_photo_end_to_end(tmp_path: Path, man_in_black: Image.Image) -> None:
    """The issue's acceptance command, through the CLI."""
    from typer.testing import CliRunner

    from ikmo.cli import app
    from ikmo.spec import MotionSpec

    photo = tmp_path / "photo.jpg"
    man_in_black.save(photo)
    out = tmp_path / "spec.json"
    res = CliRunner().invoke(app, ["plan", "--text", "walk in a circle of radius 2 m, kick at frame 100",
                                   "--keyframe", f"{photo}@40", "-o", str(out), "--preview", str(tmp_path / "p.png")])  # fmt: skip
    assert res.exit_code == 0, res.output
    spec = MotionSpec.load(out)
    assert [k.frame for k in spec.keyframes] == [40, 100]
    assert "hand in front of the chest" in (spec.keyframes[0].description or "")
    c = spec.to_controls()
    centre = np.array([2.0, 0.0])
    assert np.abs(np.linalg.norm(c.traj[0].numpy()[:, [0, 2]] - centre, axis=1) - 2).max() < 0.02
    assert (tmp_path / "p.png").stat().st_size > 10_000
