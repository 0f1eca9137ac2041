"""The converter end to end on synthetic takes (known answer from scipy), bad inputs, re-runs,
interruptions, mirroring, the CLI, and the real 012314 motion against HumanML3D's features."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from typer.testing import CliRunner

from ikmo import kinematics
from ikmo.cli import app
from ikmo.data import ConvertConfig, MotionDataset, convert, load_map, read_bvh
from ikmo.data.checks import bone_angles_deg, normalise_like_humanml3d
from ikmo.data.converter import windows
from ikmo.data.retarget import (
    MIRROR,
    RetargetOptions,
    handedness_score,
    planted_frames,
    retarget_clip,
    retarget_joints,
)
from ikmo.errors import DataError
from ikmo.skeleton import HUMANML3D
from tests.fixtures_data import synth

TARGET = HUMANML3D.target_offsets


@pytest.fixture
def takes(tmp_path):
    """Three synthetic takes in different units, up axes, rates and channel orders."""
    src = tmp_path / "src"
    specs = {
        "walk_cm_zup.bvh": {"fps": 60, "seconds": 14.0, "scale": 100.0, "up": "z", "orders": ["XYZ"] * 22, "seed": 1},
        "walk_m.bvh": {"fps": 30, "seconds": 6.0, "scale": 1.0, "up": "y", "orders": ["YZX"] * 22, "seed": 2},
        "walk_in.bvh": {"fps": 120, "seconds": 3.0, "scale": 1 / 0.0254, "up": "-z", "orders": None, "seed": 3},
    }
    truth = {}
    for name, s in specs.items():
        root, local = synth.walk(s["seconds"], s["fps"], seed=s["seed"])
        text = synth.bvh_text(root, local, s["fps"], scale=s["scale"], up=s["up"], orders=s["orders"])
        synth.write(src / name, text)
        r20, l20 = synth.resample_reference(root, local, s["fps"], 20.0)
        truth[name] = synth.fk(r20, l20)
    (src / "walk_m.txt").write_text("a person walks in a gentle left curve.\n")
    return src, truth


def _decoded(out, clip_id):
    return np.asarray(kinematics.recover_joints(np.load(out / "new_joint_vecs" / f"{clip_id}.npy")))


def test_convert_synthetic_takes_end_to_end(tmp_path, takes):
    src, truth = takes
    out = tmp_path / "out"
    report = convert([src], out, config=ConvertConfig(mirror=True), progress=False)
    d = json.loads((out / "convert_report.json").read_text())
    assert d["files_converted"] == 3 and d["files_skipped"] == 0
    by_source = {os.path.basename(f["source"]): f for f in d["files"]}
    assert by_source["walk_cm_zup.bvh"]["units"].endswith("in cm)") and by_source["walk_cm_zup.bvh"]["up"] == "z (measured)"
    assert by_source["walk_in.bvh"]["units"].endswith("in in)") and by_source["walk_in.bvh"]["up"] == "-z (measured)"
    assert {f["joint_map"] for f in d["files"]} == {"smpl-22"}
    # 14 s at 20 fps = 281 frames → windows of 197 with 48 overlap: [0,197) and [84,281).
    assert windows(281, 196, 40, 48) == [(0, 197), (84, 281)]
    for clip in report.clips:
        name = clip.id.removeprefix("M").rsplit("_", 1)[0] + ".bvh"
        feats = np.load(out / "new_joint_vecs" / f"{clip.id}.npy")
        assert feats.dtype == np.float32 and feats.shape[1] == 263 and len(feats) <= 196
        source = truth[name][clip.start : clip.start + len(feats) + 1]
        if clip.mirrored:
            source = source[:, list(MIRROR)] * np.array([-1.0, 1.0, 1.0])
        decoded = _decoded(out, clip.id)
        # The acceptance line: decoded features within 2 cm of the normalised source on every frame.
        expected = normalise_like_humanml3d(source, TARGET)[: len(decoded)]
        assert np.linalg.norm(decoded - expected, axis=-1).max() < 1e-3
        assert bone_angles_deg(decoded, source[: len(decoded)]).max() < 0.05
        np.testing.assert_allclose(np.load(out / "new_joints" / f"{clip.id}.npy"), decoded, atol=1e-6)
    texts = (out / "texts" / "walk_m_000.txt").read_text().splitlines()
    assert texts == ["a person walks in a gentle left curve.#a/DET person/NOUN walk/VERB in/ADP a/DET gentle/NOUN left/ADV curve/NOUN#0.0#0.0"]
    assert (out / "texts" / "Mwalk_m_000.txt").read_text().startswith("a person walks in a gentle right curve.")
    assert (out / "texts" / "walk_in_000.txt").read_text().startswith("a person moves.#")
    # Splits: by take, mirrored copies with their original, every clip exactly once.
    split_of = {}
    for s in ("train", "val", "test"):
        for cid in (out / f"{s}.txt").read_text().split():
            assert cid not in split_of
            split_of[cid] = s
    assert set(split_of) == {c.id for c in report.clips}
    for c in report.clips:
        assert split_of[c.id] == split_of[c.id.removeprefix("M")]
    # Mean/Std: HumanML3D's grouped std over every clip.
    from ikmo.data.stats import mean_std

    mean, std, _ = mean_std([np.load(out / "new_joint_vecs" / f"{c.id}.npy") for c in report.clips], HUMANML3D)
    np.testing.assert_allclose(np.load(out / "Mean.npy"), mean, rtol=1e-6)
    np.testing.assert_allclose(np.load(out / "Std.npy"), std, rtol=1e-6)
    ds = MotionDataset(out, "all" if not (out / "train.txt").read_text().strip() else "train", warn=False)
    assert len(ds) > 0


def test_mirrored_features_decode_to_the_mirrored_motion(tmp_path, takes):
    src, _ = takes
    out = tmp_path / "out"
    convert([src / "walk_m.bvh"], out, config=ConvertConfig(mirror=True), progress=False)
    a, m = _decoded(out, "walk_m_000"), _decoded(out, "Mwalk_m_000")
    mirrored = a[:, list(MIRROR)] * np.array([-1.0, 1.0, 1.0])
    # HumanML3D's target skeleton is not left/right symmetric (e.g. hips 10.3 vs 11.0 cm), so
    # bone directions agree exactly and positions to within the length differences.
    assert bone_angles_deg(m, mirrored).max() < 0.05
    assert np.linalg.norm(m - mirrored, axis=-1).max() < 0.02


def test_rerun_skips_finished_files_and_interruptions_leave_no_half_clip(tmp_path, takes, monkeypatch):
    src, _ = takes
    out = tmp_path / "out"
    import ikmo.data.converter as conv

    real = conv.convert_one
    calls = []

    def flaky(source, *args, **kwargs):
        calls.append(source.path.name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(source, *args, **kwargs)

    monkeypatch.setattr(conv, "convert_one", flaky)
    with pytest.raises(KeyboardInterrupt):
        convert([src], out, progress=False)
    assert not list(out.rglob(".*.npy")) and not list(out.rglob(".*.txt"))  # no temp files left
    assert not (out / "train.txt").exists()  # splits are written last
    for f in (out / "new_joint_vecs").glob("*.npy"):
        assert (out / "texts" / f"{f.stem}.txt").is_file()
        np.load(f)
    monkeypatch.setattr(conv, "convert_one", real)
    first = convert([src], out, progress=False)
    assert sorted(f.status for f in first.files) == ["cached", "converted", "converted"]
    stamp = {p: p.stat().st_mtime_ns for p in (out / "new_joint_vecs").glob("*.npy")}
    again = convert([src], out, progress=False)
    assert {f.status for f in again.files} == {"cached"}
    assert {p: p.stat().st_mtime_ns for p in (out / "new_joint_vecs").glob("*.npy")} == stamp
    changed = convert([src], out, config=ConvertConfig(overlap=20), progress=False)
    assert {f.status for f in changed.files} == {"converted"}


def _bvh(tmp_path, name="t.bvh", seconds=3.0, **kw):
    root, local = synth.walk(seconds, 30)
    return synth.write(tmp_path / name, synth.bvh_text(root, local, 30, **kw))


def test_bad_inputs_are_reported_skips(tmp_path):
    src = tmp_path / "bad"
    good = _bvh(src, "good.bvh")
    text = good.read_text()
    synth.write(src / "truncated.bvh", text[: len(text) // 2])
    lines = text.splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("Frame Time")) + 1
    lines[first] = " ".join(lines[first].split()[:-3])
    synth.write(src / "fewer_channels.bvh", "\n".join(lines) + "\n")
    lines = text.splitlines()
    lines[first + 5] = lines[first + 5].replace(lines[first + 5].split()[4], "nan", 1)
    synth.write(src / "nan.bvh", "\n".join(lines) + "\n")
    renamed = {n: f"bone{i}" for i, n in enumerate(synth.NAMES)}
    _bvh(src, "unknown.bvh", names=tuple(renamed.values()))
    synth.write(src / "lonely" / "05_01.amc", synth.amc_text(200))
    _bvh(src, "short.bvh", seconds=1.5)
    synth.write(src / "notes.md", "not motion")
    report = convert([src, src / "notes.md"], tmp_path / "out", progress=False)
    reasons = {os.path.basename(f.source): f.reason for f in report.skipped}
    assert set(reasons) == {"truncated.bvh", "fewer_channels.bvh", "nan.bvh", "unknown.bvh", "05_01.amc", "short.bvh", "notes.md"}
    cut = reasons["truncated.bvh"]
    assert re_line(cut) and ("truncated?" in cut or "values, the hierarchy declares" in cut)
    assert re_line(reasons["fewer_channels.bvh"]) and "frame 0 has 66 values, the hierarchy declares 69 channels" in reasons["fewer_channels.bvh"]
    assert re_line(reasons["nan.bvh"]) and "non-finite" in reasons["nan.bvh"]
    assert "unknown skeleton" in reasons["unknown.bvh"] and "--mapping" in reasons["unknown.bvh"]
    assert "without its ASF skeleton" in reasons["05_01.amc"]
    assert "take too short: 31 frames" in reasons["short.bvh"]
    assert "unsupported format .md" in reasons["notes.md"]
    saved = json.loads((tmp_path / "out" / "convert_report.json").read_text())
    assert {os.path.basename(s["source"]) for s in saved["skipped"]} == set(reasons)
    # The unknown rig converts with a mapping file.
    mapping = {"name": "renamed", "joints": {j: renamed[n] for j, n in zip(HUMANML3D.joint_names, synth.NAMES, strict=True)}}
    (tmp_path / "map.json").write_text(json.dumps(mapping))
    ok = convert([src / "unknown.bvh"], tmp_path / "out2", mapping=tmp_path / "map.json", progress=False)
    assert ok.files[0].status == "converted" and ok.files[0].joint_map == "renamed"
    # The lonely AMC converts once its skeleton is named (this ASF has legs only: it cannot map,
    # and says so).
    synth.write(tmp_path / "skel.asf", synth.ASF_TEXT)
    with pytest.raises(DataError, match=r"no clip was converted; skipped: 05_01\.amc: .*unknown skeleton"):
        convert([src / "lonely"], tmp_path / "out3", config=ConvertConfig(asf=str(tmp_path / "skel.asf")), progress=False)
    saved = json.loads((tmp_path / "out3" / "convert_report.json").read_text())
    assert "unknown skeleton" in saved["skipped"][0]["reason"]  # the report is written even then


def re_line(message: str) -> bool:
    import re

    return re.search(r"\.bvh:\d+: ", message) is not None


def test_empty_and_missing_inputs(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no motion files"):
        convert([tmp_path / "empty"], tmp_path / "out", progress=False)
    with pytest.raises(DataError, match="no such file or folder"):
        convert([tmp_path / "nope.bvh"], tmp_path / "out", progress=False)
    synth.write(tmp_path / "only" / "x.bvh", "HIERARCHY\n")
    with pytest.raises(DataError, match="no clip was converted"):
        convert([tmp_path / "only"], tmp_path / "out", progress=False)


def test_mapping_files_are_validated(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("name: x\njoints:\n  pelvis: Hips\n")
    with pytest.raises(DataError, match=r"m\.yaml: invalid joint map: joints: .*missing left_hip"):
        load_map(p)
    p = tmp_path / "m.json"
    p.write_text("{not json")
    with pytest.raises(DataError, match=r"not valid json"):
        load_map(p)
    joints = dict.fromkeys(HUMANML3D.joint_names, "Hips") | {"spine1": {"Spine": 0.5, "Spine1": 0.4}}
    p.write_text(json.dumps({"joints": joints}))
    with pytest.raises(DataError, match="blend weights must sum to 1"):
        load_map(p)
    p = tmp_path / "m.toml"
    p.write_text('units = "parsecs"\n[joints]\npelvis = "Hips"\n')
    with pytest.raises(DataError, match="units must be one of"):
        load_map(p)


def test_handedness_check_and_fix(tmp_path):
    root, local = synth.walk(3.0, 30)
    swapped = list(synth.NAMES)
    for i, n in enumerate(synth.NAMES):
        swapped[i] = n.replace("Left", "Tmp").replace("Right", "Left").replace("Tmp", "Right")
    path = synth.write(tmp_path / "mirrored.bvh", synth.bvh_text(root, local, 30, names=tuple(swapped)))
    with pytest.raises(DataError, match="left and right look swapped"):
        retarget_clip(read_bvh(path))
    fixed = retarget_clip(read_bvh(path), opts=RetargetOptions(handedness="fix"))
    assert "mirrored" in fixed.notes[-1]


def sprint(frames: int = 80, fps: float = 20.0, speed: float = 6.0) -> np.ndarray:
    """A sprint-like take of a correct rig facing +z: each foot stands for 15 % of its stride
    (flat, toes forward) and swings for the rest, kicked up behind the body, toes pointing back."""
    from ikmo.data.joint_maps import HUMANML3D_JOINTS

    j = {n: i for i, n in enumerate(HUMANML3D_JOINTS)}
    stride = 20  # frames
    out = np.zeros((frames, 22, 3))
    rng = np.random.default_rng(0)
    rest = rng.normal(0, 0.1, size=(22, 3)) + np.array([0, 0.9, 0])  # distinct joints for the other bones
    for t in range(frames):
        pelvis = np.array([0.0, 0.95, speed * t / fps])
        out[t] = rest + pelvis - rest[0]
        out[t, 0] = pelvis
        for side, x, offset in (("left", 0.1, 0), ("right", -0.1, stride // 2)):
            out[t, j[f"{side}_hip"]] = pelvis + np.array([x, -0.05, 0])
            out[t, j[f"{side}_shoulder"]] = pelvis + np.array([1.8 * x, 0.5, 0])
            phase = ((t + offset) % stride) / stride
            if phase < 0.15:  # planted where it landed
                landed = t - round(phase * stride)
                ankle = np.array([x, 0.08, speed * landed / fps + 0.3])
                toe = [0, -0.05, 0.14]
            else:  # kicked up behind
                ankle = pelvis + np.array([x, -0.45, -0.35])
                toe = [0, -0.06, -0.13]
            out[t, j[f"{side}_ankle"]] = ankle
            out[t, j[f"{side}_foot"]] = ankle + toe
    return out


def test_a_sprint_of_a_correct_rig_passes_the_handedness_check(tmp_path):
    joints = sprint()
    planted = planted_frames(joints, 20.0)
    assert 0.05 < planted["left"].mean() < 0.25 and 0.05 < planted["right"].mean() < 0.25
    # Over the whole take the toes point backwards more often than forwards ...
    toes = joints[:, [10, 11]] - joints[:, [7, 8]]  # left/right foot − ankle
    assert np.mean(np.sign(toes[..., 2])) < -0.4
    # ... but the standing feet point forwards: the take is right-handed and converts as it is.
    assert handedness_score(joints, 20.0) == 1.0
    r = retarget_joints(joints, tmp_path / "sprint.npy", fps=20.0)
    assert not any("mirrored" in n for n in r.notes)
    swapped = joints[:, list(MIRROR)]  # left and right labels swapped, geometry kept
    with pytest.raises(DataError, match="left and right look swapped"):
        retarget_joints(swapped, tmp_path / "swapped.npy", fps=20.0)


def test_units_and_up_can_be_given(tmp_path):
    path = _bvh(tmp_path, scale=100.0, up="z")
    r = retarget_clip(read_bvh(path), opts=RetargetOptions(units="cm", up="z"))
    assert (r.units_from, r.up_from, r.metres_per_unit) == ("given", "given", 0.01)
    with pytest.raises(DataError, match="cannot infer the length unit"):
        retarget_clip(read_bvh(_bvh(tmp_path, "tiny.bvh", scale=3e-6)))


def test_fps_override_by_pattern(tmp_path):
    path = _bvh(tmp_path, "salsa_01.bvh", seconds=4.0)
    out = convert([path], tmp_path / "o", config=ConvertConfig(fps_override=(("salsa_*.bvh", 15.0),)), progress=False)
    rec = out.files[0]
    assert rec.fps_used == 15.0 and rec.fps_header == pytest.approx(30.0, rel=1e-5)
    assert rec.frames_20fps == int(4.0 * 30 * 20 / 15) + 1  # the same frames, played slower


def test_real_012314_matches_humanml3d(shared, tmp_path):
    """Joints of the real 012314 as .npy → features like HumanML3D's own new_joint_vecs."""
    ref = shared / "reference" / "humanml3d"
    with np.load(shared / "reference" / "parity-public.npz") as z:
        process_real = z["process_real"]
    report = convert([ref / "new_joints" / "012314.npy"], tmp_path / "out", progress=False)
    (clip,) = report.clips
    ours = np.load(tmp_path / "out" / "new_joint_vecs" / f"{clip.id}.npy")
    released = np.load(ref / "new_joint_vecs" / "012314.npy")[: len(ours)]
    assert ours.shape == process_real.shape == (169, 263)
    assert np.abs(ours - process_real).max() < 1e-4
    gap_field = np.abs(process_real - released).max()  # the original pipeline's own round trip (~0.013)
    assert np.abs(ours - released).max() <= gap_field + 1e-4


def test_cli(tmp_path, takes):
    src, _ = takes
    runner = CliRunner()
    out = tmp_path / "cli"
    res = runner.invoke(app, ["data", "convert", str(src / "walk_m.bvh"), "-o", str(out), "--mirror", "--quiet"])
    assert res.exit_code == 0, res.output
    assert "clips" in res.output and (out / "Mean.npy").is_file()
    res = runner.invoke(app, ["data", "info", str(out)])
    assert res.exit_code == 0 and "humanml3d" in res.output
    res = runner.invoke(app, ["data", "maps", "--show", "smpl-22"])
    assert res.exit_code == 0
    (tmp_path / "map.json").write_text(res.output)
    assert load_map(tmp_path / "map.json").joints["left_foot"] == ["LeftToe", "LeftToeBase"]
    res = runner.invoke(app, ["data", "plot", str(out), "walk_m_000", "-o", str(tmp_path / "png")])
    assert res.exit_code == 0 and (tmp_path / "png" / "walk_m_000.png").stat().st_size > 10_000
    res = runner.invoke(app, ["data", "plot", str(src / "walk_cm_zup.bvh"), "-o", str(tmp_path / "png")])
    assert res.exit_code == 0 and (tmp_path / "png" / "walk_cm_zup.png").is_file()
    res = runner.invoke(app, ["data", "convert", str(tmp_path / "missing"), "-o", str(out)])
    assert res.exit_code == 2 and "no such file or folder" in res.output
    res = runner.invoke(app, ["data", "convert", str(src), "-o", str(out), "--fps-override", "x=abc"])
    assert res.exit_code != 0
