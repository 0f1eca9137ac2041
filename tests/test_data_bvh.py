"""BVH reader: forward kinematics against scipy and bvhio, channel orders, malformed files (fuzzed)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ikmo.data.bvh import parse_bvh, read_bvh
from ikmo.errors import DataError
from tests.fixtures_data import synth

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]


def _small_bvh(frames: int = 4) -> str:
    root, local = synth.walk((frames - 1) / 30, 30)
    return synth.bvh_text(root, local, 30, orders=["ZYX"] * 22, position_channels=(3,))


def test_fk_matches_scipy_for_every_channel_order(rng):
    root, local = synth.walk(2.0, 30)
    expected = synth.fk(root, local)
    orders = [ORDERS[i] for i in rng.integers(0, 6, size=22)]
    clip = parse_bvh(synth.bvh_text(root, local, 30, orders=orders, position_channels=(3, 9, 16)), "walk.bvh")
    assert clip.fps == 30.0
    assert clip.names[: len(synth.NAMES)] != ()  # end sites are appended in file order
    pos = clip.positions(list(synth.NAMES))
    got = np.stack([pos[n] for n in synth.NAMES], axis=1)
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_position_channels_replace_the_offset():
    text = """HIERARCHY
ROOT a
{
  OFFSET 5 5 5
  CHANNELS 3 Xposition Yposition Zposition
  JOINT b
  {
    OFFSET 1 0 0
    CHANNELS 4 Yposition Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 2 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
0 0 0 0 0 0 0
1 2 3 7 0 0 90
"""
    clip = parse_bvh(text, "t.bvh")
    pos = clip.global_positions()
    assert clip.names == ("a", "b", "b_end")
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [1, 0, 0], [1, 2, 0]], atol=1e-12)
    # frame 1: root at (1,2,3); b's Yposition channel replaces its offset's y (7); b turns 90° about Z.
    np.testing.assert_allclose(pos[1], [[1, 2, 3], [2, 9, 3], [0, 9, 3]], atol=1e-9)
    assert clip.fps == 2.0


def test_frame_time_is_snapped_to_the_rate_it_rounds():
    assert parse_bvh(_small_bvh().replace("Frame Time: 0.0333333", "Frame Time: 0.033333"), "x.bvh").fps == 30.0
    clip = parse_bvh(_small_bvh().replace("Frame Time: 0.0333333", "Frame Time: 0.0416667"), "x.bvh")
    assert clip.fps == 24.0 and abs(clip.fps_header - 24.0) > 1e-6


def _data_start(t: str) -> int:
    return t.index("\n", t.index("Frame Time")) + 1


def _drop_value(t: str) -> str:
    start = _data_start(t)
    line_end = t.index("\n", start)
    line = t[start:line_end].split()
    return t[:start] + " ".join(line[:-1]) + t[line_end:]


def _set_value(t: str, value: str) -> str:
    start = _data_start(t)
    line_end = t.index("\n", start)
    line = t[start:line_end].split()
    line[7] = value
    return t[:start] + " ".join(line) + t[line_end:]


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda t: t[: t.rindex("\n", 0, len(t) - 2)], r"declares 5 frames but the file ends after 4 \(truncated\?\)"),
        (_drop_value, r"frame 0 has 71 values, the hierarchy declares 72 channels"),
        (lambda t: _set_value(t, "nan"), r"non-finite value"),
        (lambda t: _set_value(t, "1e999"), r"non-finite value"),
        (lambda t: _set_value(t, "12,5"), r"holds '12,5', which is not a number"),
        (lambda t: t.replace("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 3 Zrotation Yrotation", 1), r"declares 3 channels but lists 2"),
        (lambda t: t.replace("Frames: 5", "Frames: five"), r"'Frames' must be followed by a number"),
        (lambda t: t.replace("Frame Time: 0.0333333", "Frame Time: 0"), r"'Frame Time' must be a positive number"),
        (lambda t: t.replace("HIERARCHY", "HIERARCHX"), r"not a BVH file"),
        (lambda t: t.replace("JOINT LeftLeg", "JOINT LeftUpLeg"), r"joint name 'LeftUpLeg' is used twice"),
        (lambda t: t[: t.index("MOTION")], r"file ends inside the HIERARCHY section"),
        (lambda t: t.replace("Xrotation", "Wrotation", 1), r"CHANNELS of 'Hips' declares 6 channels but lists 5 valid"),
        (lambda t: t + "1 2 3\n", r"more frame lines than the 5"),
    ],
)
def test_malformed_files_name_file_and_line(mutate, message):
    text = mutate(_small_bvh(5))
    with pytest.raises(DataError, match=r"^bad\.bvh:\d+: .*" + message):
        parse_bvh(text, "bad.bvh")


def test_read_bvh_names_a_missing_file(tmp_path):
    with pytest.raises(DataError, match="cannot read the file"):
        read_bvh(tmp_path / "nope.bvh")


def test_empty_file(tmp_path):
    p = synth.write(tmp_path / "empty.bvh", "")
    with pytest.raises(DataError, match=r"empty\.bvh:1: empty file"):
        read_bvh(p)


_ERROR = re.compile(r"^fuzz\.bvh:\d+: ")
_BASE = _small_bvh(3)


def _check(text: str) -> None:
    error: DataError | None = None
    try:
        clip = parse_bvh(text, "fuzz.bvh")
    except DataError as e:
        error = e
    if error is not None:
        assert _ERROR.match(str(error)), f"error without file and line: {error}"
        return
    assert clip.rotations.shape == (clip.frames, clip.n_joints, 4)
    assert np.all(np.isfinite(clip.rotations)) and np.all(np.isfinite(clip.offsets))
    assert np.all(np.isfinite(clip.global_positions()))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cut=st.integers(min_value=0, max_value=len(_BASE)))
def test_fuzz_truncated_anywhere(cut):
    _check(_BASE[:cut])


_JUNK = st.sampled_from(["nan", "inf", "-inf", "1e999", "x", "{", "}", "JOINT", "End", "Site", "ROOT", "MOTION", "", "-", "CHANNELS", "7", "-3", "0.5.5", "\x00", "é"])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_token_edits(data):
    tokens = re.split(r"(\s+)", _BASE)
    words = [i for i, t in enumerate(tokens) if t and not t.isspace()]
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.sampled_from(words))
        action = data.draw(st.sampled_from(["drop", "junk", "dup"]))
        if action == "drop":
            tokens[i] = ""
        elif action == "junk":
            tokens[i] = data.draw(_JUNK)
        else:
            tokens[i] = tokens[i] + " " + tokens[i]
    _check("".join(tokens))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(blob=st.text(max_size=400), at=st.integers(min_value=0, max_value=len(_BASE)))
def test_fuzz_inserted_text(blob, at):
    _check(_BASE[:at] + blob + _BASE[at:])


def test_deep_hierarchy_does_not_recurse():
    depth = 3000
    lines = ["HIERARCHY", "ROOT j0", "{", "OFFSET 0 0 0", "CHANNELS 3 Xposition Yposition Zposition"]
    for k in range(1, depth):
        lines += [f"JOINT j{k}", "{", "OFFSET 0 1 0", "CHANNELS 1 Zrotation"]
    lines += ["}"] * depth
    lines += ["MOTION", "Frames: 1", "Frame Time: 0.1", " ".join(["0"] * (3 + depth - 1))]
    clip = parse_bvh("\n".join(lines), "deep.bvh")
    assert clip.n_joints == depth


def _bvhio_positions(path: Path, frames: list[int]) -> tuple[list[str], np.ndarray]:
    bvhio = pytest.importorskip("bvhio")  # the independent reference (a dev dependency)
    root = bvhio.readAsHierarchy(str(path))
    layout = root.layout()
    out = []
    for f in frames:
        root.loadPose(f)
        out.append([list(j.PositionWorld) for j, _, _ in layout])
    return [j.Name for j, _, _ in layout], np.array(out)


def test_matches_bvhio_on_random_hierarchies(tmp_path, rng):
    """Random trees, random channel orders, position channels on inner joints, odd units."""
    for trial in range(3):
        n = int(rng.integers(3, 12))
        parents = (-1, *(int(rng.integers(0, k)) for k in range(1, n)))
        offsets = rng.normal(scale=20.0, size=(n, 3))
        names = tuple(f"j{k}" for k in range(n))
        t = 7
        root = rng.normal(scale=50.0, size=(t, 3))
        local = Rotation.random(t * n, random_state=int(rng.integers(1 << 30)))
        orders = [ORDERS[i] for i in rng.integers(0, 6, size=n)]
        inner = tuple(k for k in range(1, n) if rng.random() < 0.3)
        text = synth.bvh_text(
            root, local, 30, names=names, offsets=offsets, parents=parents, orders=orders, position_channels=inner
        )
        path = synth.write(tmp_path / f"r{trial}.bvh", text)
        clip = read_bvh(path)
        ours = clip.global_positions()
        ref_names, ref = _bvhio_positions(path, list(range(t)))
        scale = float(np.abs(ref).max())
        got = np.stack([ours[:, clip.names.index(nm)] for nm in ref_names], axis=1)
        np.testing.assert_allclose(got, ref, atol=1e-5 * scale)  # bvhio computes in float32
        by_index = np.stack([ours[:, clip.names.index(nm)] for nm in names], axis=1)
        np.testing.assert_allclose(by_index, synth.fk(root, local, offsets, parents), atol=1e-7 * scale + 1e-5)  # text rounds to 1e-6
