"""Captions written from a motion's geometry (ikmo/data/motion_text.py): each rule on a motion
made to show it, and the folder writer, the dataset reader and training's caption draw."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ikmo.agents.geometry import rot_y, rotate_about_pelvis
from ikmo.agents.poses import library_pose
from ikmo.data.motion_text import captions_for, measure

FPS = 20.0


def _moving(speed: float, frames: int = 80, direction: float = 0.0) -> np.ndarray:
    """The standing pose carried along ``direction`` (radians, 0 = forward) at ``speed`` m/s."""
    stand = library_pose("stand")
    step = speed / FPS * np.array([math.sin(direction), 0.0, math.cos(direction)])
    return np.stack([stand + k * step for k in range(frames)])


def test_standing_walking_running_and_their_directions() -> None:
    assert measure(_moving(0.0)).direction == ""
    assert measure(_moving(1.2)).direction == "forward"
    assert measure(_moving(1.2, direction=math.pi)).direction == "backward"
    assert measure(_moving(1.0, direction=math.pi / 2)).direction == "to the left"  # +X is the person's left
    rng = np.random.default_rng(0)
    assert any("runs forward" in c for c in captions_for(_moving(3.0), rng))
    assert all("runs" not in c for c in captions_for(_moving(1.2), rng))
    assert any(("stands" in c or "stays in place" in c) for c in captions_for(_moving(0.0), rng))


def test_turning_on_the_spot_and_walking_a_circle() -> None:
    stand = library_pose("stand")
    around = np.stack([rotate_about_pelvis(stand, rot_y(math.pi * k / 59)) for k in range(60)])
    facts = measure(around)
    assert facts.direction == "" and facts.turn == pytest.approx(180, abs=1)
    assert any("turns" in c and "around" in c for c in captions_for(around, np.random.default_rng(1)))
    # A full circle to the person's left, facing along the path.
    t = 120
    angles = np.linspace(0, 2 * math.pi, t)
    circle = []
    for a in angles:
        pose = rotate_about_pelvis(stand, rot_y(a))
        pose = pose + np.array([1.5 * (1 - math.cos(a)), 0.0, 1.5 * math.sin(a)]) - pose[0] * [1, 0, 1]
        circle.append(pose)
    captions = captions_for(np.stack(circle), np.random.default_rng(2))
    assert any("in a circle to the left" in c for c in captions), captions


def test_raising_and_waving_a_hand_and_jumping() -> None:
    stand, up = library_pose("stand"), library_pose("arms-up")
    raise_both = np.stack([stand + (up - stand) * min(1.0, k / 30) for k in range(60)])
    assert measure(raise_both).arms == ("raises both hands",)
    wave = []
    for k in range(80):
        pose = up.copy()
        pose[21, 0] += 0.15 * math.sin(2 * math.pi * k / 20)  # right wrist side to side, four times
        pose[19, 0] += 0.07 * math.sin(2 * math.pi * k / 20)
        wave.append(pose)
    facts = measure(np.stack(wave))
    assert "waves the right hand" in facts.arms and all("left" not in a for a in facts.arms)
    lift = [0.35 * math.sin(math.pi * (k - 20) / 20) if 20 <= k < 40 else 0.0 for k in range(60)]
    hop = np.stack([stand + np.array([0.0, h, 0.0]) for h in lift])
    assert measure(hop).jumps and not measure(_moving(1.2)).jumps


def test_captions_are_distinct_seeded_and_end_with_a_full_stop() -> None:
    motion = _moving(1.2)
    a = captions_for(motion, np.random.default_rng(5))
    assert a == captions_for(motion, np.random.default_rng(5))
    assert len(set(a)) == len(a) >= 2 and all(c.endswith(".") for c in a)


def test_the_folder_writer_the_dataset_and_the_caption_draw(tmp_path) -> None:
    from ikmo.data.dataset import MotionDataset
    from ikmo.data.motion_text import write_generated_captions
    from ikmo.train.batches import Sharding, StepBatches
    from tests.model_fixtures import make_dataset

    root = make_dataset(tmp_path / "ds", n=8, frames=48)
    assert write_generated_captions(root, progress=False) == (8, 0)
    first = (root / "texts_generated" / "000000.txt").read_text()
    write_generated_captions(root, progress=False)
    assert (root / "texts_generated" / "000000.txt").read_text() == first  # seeded by the clip id
    ds = MotionDataset(root, "train", warn=False)
    own = {c for i in range(len(ds)) for c in ds.captions(i)}
    generated = {c for i in range(len(ds)) for c in ds.generated_captions(i)}
    assert generated and not generated & own
    drawn = {c for s in range(20) for c in StepBatches(ds, 2, 0, Sharding(), 0, 20, generated_share=0.5)[s]["caption"]}
    assert drawn & own and drawn & generated
    plain = {c for s in range(20) for c in StepBatches(ds, 2, 0, Sharding(), 0, 20)[s]["caption"]}
    assert plain <= own  # the default draws the clips' own captions, as before


def test_a_share_of_generated_captions_without_any_on_disk_is_an_error(tmp_path) -> None:
    """A run asked to draw captions written from the motion must not silently train on the
    clips' own captions alone because `ikmo data captions` was never run on its data."""
    import pytest

    from ikmo.train import train
    from ikmo.train.config import ConfigError, load_train_config
    from tests.model_fixtures import make_dataset

    root = make_dataset(tmp_path / "ds", n=8, frames=48)
    cfg = load_train_config(None, task="base", data=str(root), out=str(tmp_path / "run"), preset="tiny", steps=2,
                            batch_size=2, num_workers=0, generated_captions=0.5)
    with pytest.raises(ConfigError, match=r"generated_captions: a share of 0.5 .* has no texts_generated/ .*ikmo data captions"):
        train(cfg, progress=False)
    assert not (tmp_path / "run" / "model.safetensors").exists()
