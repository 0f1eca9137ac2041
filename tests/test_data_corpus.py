"""The shared corpora, on a sample with one take of every skeleton: every file converts (or is
reported), decoded features stay within 2 cm of the retargeted source joints on every frame,
the readers agree with bvhio and with CMU's own BVH conversion, metadata becomes captions,
takes and frame rates. (The whole corpus: ``benchmarks/data_prepare.py``.)"""

from __future__ import annotations

import json
import shutil
import tarfile
from pathlib import Path

import numpy as np
import pytest
from torch.utils.data import DataLoader

from ikmo import kinematics
from ikmo.data import ConvertConfig, MotionDataset, collate_motions, convert, read_amc, read_bvh
from ikmo.data.checks import bone_angles_deg, normalise_like_humanml3d
from ikmo.data.converter import windows
from ikmo.data.retarget import retarget_clip
from ikmo.data.sources import BandaiLabels, OpenManifest
from ikmo.skeleton import HUMANML3D

OPEN_SAMPLE = (
    "cmu-acrnn-bvh/standard.bvh",
    "cmu-acrnn-bvh/martial/04.bvh",
    "cmu-acrnn-bvh/salsa/10.bvh",
    "cmu-acrnn-bvh/salsa/25.bvh",
    "cmu-asfamc/subjects/02/02.asf",
    "cmu-asfamc/subjects/02/02_01.amc",
    "cmu-asfamc/subjects/02/02_03.amc",
    "cmu-asfamc/subjects/01/01.asf",
    "cmu-asfamc/subjects/01/01_01.amc",
    "cmu-bvh/01_01.bvh",
    "cmu-bvh/131_03.bvh",
    "cmu-bvh/cmu_12_01_walk.bvh",
    "cmu-iclone-bvh/subjects/007/007_01.bvh",
    "cmu-iclone-bvh/subjects/006/006_09.bvh",
    "freemocap-lafan/test2.bvh",
    "freemocap-lafan/test3.bvh",
    "momask/template.bvh",
)
_BANDAI = "dataset/Bandai-Namco-Research-Motiondataset-2/"
BANDAI_SAMPLE = tuple(
    _BANDAI + p
    for p in (
        "cfg/content_label.txt",
        "cfg/style_label.txt",
        *(
            f"data/dataset-2_{n}.{ext}"
            for n in (
                "raise-up-both-hands_active_001",  # 38 frames at 30 fps: under HumanML3D's 2 s
                "raise-up-both-hands_youthful_001",  # 61 frames: exactly 2 s at 20 fps
                "raise-up-both-hands_youthful_002",
                "raise-up-left-hand_elderly_001",
                "raise-up-right-hand_masculine_004",
                "run_active_001",
            )
            for ext in ("bvh", "json")
        ),
    )
)


def _extract(archive: Path, members: tuple[str, ...], dest: Path) -> Path:
    """Stream the archive once, keeping ``members``, stopping when all are out."""
    want = set(members)
    with tarfile.open(archive, "r:xz") as tf:
        for m in tf:
            if m.name in want:
                tf.extract(m, dest, filter="data")
                want.discard(m.name)
                if not want:
                    break
    assert not want, f"not in {archive.name}: {sorted(want)}"
    return dest


@pytest.fixture(scope="session")
def open_sample(shared, tmp_path_factory) -> Path:
    root = _extract(shared / "data" / "open" / "open-mocap.tar.xz", OPEN_SAMPLE, tmp_path_factory.mktemp("open"))
    shutil.copy(shared / "data" / "open" / "manifest.json", root / "manifest.json")
    return root


@pytest.fixture(scope="session")
def bandai_sample(shared, tmp_path_factory) -> Path:
    root = _extract(shared / "data" / "bandai2" / "bandai2-bvh.tar.xz", BANDAI_SAMPLE, tmp_path_factory.mktemp("bandai"))
    return root / _BANDAI


@pytest.fixture(scope="session")
def converted(open_sample, bandai_sample, tmp_path_factory):
    out = tmp_path_factory.mktemp("converted")
    open_files = [open_sample / p for p in OPEN_SAMPLE if not p.endswith(".asf")]
    reports = {
        "open": convert(open_files, out / "open", info=OpenManifest(open_sample), config=ConvertConfig(mirror=True), progress=False),
        "bandai2": convert(sorted((bandai_sample / "data").glob("*.bvh")), out / "bandai2", info=BandaiLabels(bandai_sample), progress=False),
    }
    return out, reports


def test_every_sampled_file_converts_or_is_reported(converted):
    _, reports = converted
    open_skips = {Path(f.source).name: f.reason for f in reports["open"].skipped}
    assert set(open_skips) == {"standard.bvh", "02_03.amc"}  # 3 frames (a skeleton file) and a 1.4 s take
    assert all("take too short" in r for r in open_skips.values())
    maps = {Path(f.source).name: f.joint_map for f in reports["open"].files if f.status == "converted"}
    assert maps == {
        "04.bvh": "poser-43", "10.bvh": "poser-43", "25.bvh": "poser-43", "02_01.amc": "cmu-asf", "01_01.amc": "cmu-asf",
        "01_01.bvh": "cmu-bvh", "131_03.bvh": "cmu-bvh-b", "cmu_12_01_walk.bvh": "cmu-bvh", "007_01.bvh": "iclone-cc-base",
        "006_09.bvh": "iclone-cc-base", "test2.bvh": "smpl-22", "test3.bvh": "blender-19", "template.bvh": "smpl-22",
    }  # fmt: skip
    bandai_skips = {Path(f.source).name for f in reports["bandai2"].skipped}
    assert bandai_skips == {"dataset-2_raise-up-both-hands_active_001.bvh"}
    assert {f.joint_map for f in reports["bandai2"].files if f.status == "converted"} == {"bandai-namco"}


def _source_joints(path: Path, fps: float | None) -> np.ndarray:
    clip = read_amc(path) if path.suffix == ".amc" else read_bvh(path)
    if fps is not None:
        clip = clip.with_fps(fps)
    return retarget_clip(clip).joints


def test_decoded_features_stay_within_2cm_of_the_retargeted_source(converted):
    """The acceptance line, recomputed here from the source files for every clip and frame."""
    out, reports = converted
    worst = 0.0
    for name, report in reports.items():
        for rec in report.files:
            if rec.status != "converted":
                continue
            joints = _source_joints(Path(rec.source), rec.fps_used if "corpus metadata" in " ".join(rec.notes) else None)
            spans = windows(len(joints), 196, 40, 48)
            assert len(spans) == sum(not c.mirrored for c in rec.clips)
            for clip in rec.clips:
                if clip.mirrored:
                    continue
                a = clip.start
                b = next(e for s, e in spans if s == a)
                decoded = np.asarray(kinematics.recover_joints(np.load(out / name / "new_joint_vecs" / f"{clip.id}.npy")))
                source = joints[a:b]
                expected = normalise_like_humanml3d(source, HUMANML3D.target_offsets)[: len(decoded)]
                err = float(np.linalg.norm(decoded - expected, axis=-1).max())
                assert err < 0.02, f"{clip.id}: {err * 100:.2f} cm"
                assert bone_angles_deg(decoded, source[: len(decoded)]).max() < 0.05
                worst = max(worst, err)
    assert worst < 1e-3  # in practice float32 round-off, far inside the 2 cm line


def test_metadata_becomes_takes_captions_and_frame_rates(converted):
    out, reports = converted
    by_name = {Path(f.source).relative_to(Path(f.source).parents[1]).as_posix(): f for r in reports.values() for f in r.files}
    salsa10, salsa25 = by_name["salsa/10.bvh"], by_name["salsa/25.bvh"]
    assert salsa10.take == salsa25.take == "acrnn-salsa:10"  # two partners of one take
    assert salsa10.fps_used == 60.0 and abs(salsa10.fps_header - 120.0) < 0.01
    assert any("60 fps" in n for n in salsa10.notes)
    assert by_name["cmu-bvh/01_01.bvh"].take == by_name["01/01_01.amc"].take == "cmu:01_01"
    split = {}
    for s in ("train", "val", "test"):
        for cid in (out / "open" / f"{s}.txt").read_text().split():
            split[cid] = s
    for take in ("acrnn-salsa:10", "cmu:01_01"):
        assert len({split[c.id] for r in reports["open"].files for c in r.clips if c.take == take}) == 1
    assert by_name["02/02_01.amc"].clips[0].captions == ["a person walks."]
    assert by_name["cmu-bvh/131_03.bvh"].clips[0].captions == ["a person starts to hop and then stops."]
    assert by_name["freemocap-lafan/test3.bvh"].clips[0].captions == ["a person moves."]  # no description
    run = next(f for f in reports["bandai2"].files if "run_active" in f.source)
    assert run.clips[0].captions[0] == "a person runs forward energetically."
    text = (out / "bandai2" / "texts" / f"{run.clips[0].id}.txt").read_text().splitlines()[0]
    assert text.startswith("a person runs forward energetically.#a/DET person/NOUN run/VERB forward/ADV")
    report = json.loads((out / "open" / "convert_report.json").read_text())
    assert report["clips"] == len(reports["open"].clips) and report["files_skipped"] == 2


def test_dataset_reads_the_converted_folders_with_workers(converted):
    out, _ = converted
    for name in ("open", "bandai2"):
        split = next(s for s in ("train", "test", "val") if (out / name / f"{s}.txt").read_text().strip())
        ds = MotionDataset(out / name, split, warn=False, seed=0)
        loader = DataLoader(ds, batch_size=4, num_workers=2, collate_fn=collate_motions, shuffle=True)
        n = 0
        for batch in loader:
            assert batch["motion"].shape[-1] == 263 and batch["mask"].any(1).all()
            n += len(batch["id"])
        assert n == len(ds) > 0


def test_amc_fk_matches_cmus_own_bvh_conversion(open_sample):
    """CMU trial 01_01 as ASF/AMC and as the CMU BVH (one leading T-pose frame, thorax dropped)."""
    amc = read_amc(open_sample / "cmu-asfamc/subjects/01/01_01.amc")
    bvh = read_bvh(open_sample / "cmu-bvh/01_01.bvh")
    pa, pb = amc.global_positions(), bvh.global_positions()[1:]
    for a, b in (("root", "Hips"), ("lfemur", "LeftUpLeg"), ("ltibia", "LeftLeg"), ("lfoot", "LeftFoot"),
                 ("rtoes", "RightToeBase"), ("upperback", "Spine"), ("thorax", "Spine1")):  # fmt: skip
        np.testing.assert_allclose(pa[:, amc.names.index(a)], pb[:, bvh.names.index(b)], atol=1e-3)
    for (a0, a1), (b0, b1) in ((("lhumerus", "lradius"), ("LeftArm", "LeftForeArm")), (("rradius", "rwrist"), ("RightForeArm", "RightHand"))):
        arm_a = pa[:, amc.names.index(a1)] - pa[:, amc.names.index(a0)]
        arm_b = pb[:, bvh.names.index(b1)] - pb[:, bvh.names.index(b0)]
        np.testing.assert_allclose(arm_a, arm_b, atol=1e-3)


@pytest.mark.parametrize(
    "member",
    ["cmu-acrnn-bvh/standard.bvh", "cmu-bvh/131_03.bvh", "cmu-iclone-bvh/subjects/007/007_01.bvh",
     "freemocap-lafan/test3.bvh", "momask/template.bvh"],
)  # fmt: skip
def test_real_files_match_bvhio(open_sample, member):
    _check_bvhio(open_sample / member)


def test_bandai_file_matches_bvhio(bandai_sample):
    _check_bvhio(bandai_sample / "data" / "dataset-2_run_active_001.bvh")


def _check_bvhio(path: Path) -> None:
    bvhio = pytest.importorskip("bvhio")  # the independent reference (a dev dependency)
    clip = read_bvh(path)
    ours = clip.global_positions()
    root = bvhio.readAsHierarchy(str(path))
    layout = root.layout()
    frames = sorted({0, clip.frames // 2, clip.frames - 1})
    scale = float(np.abs(ours).max())
    for f in frames:
        root.loadPose(f)
        ref = np.array([list(j.PositionWorld) for j, _, _ in layout])
        got = np.array([ours[f, clip.names.index(j.Name)] for j, _, _ in layout])
        np.testing.assert_allclose(got, ref, atol=2e-6 * scale)  # bvhio is float32
