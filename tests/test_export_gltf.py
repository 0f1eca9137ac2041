"""glTF 2.0 export, read back by a small reader written here from the spec (not the writer's library)."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ikmo.export import fit_motion
from ikmo.export.gltf import glb_bytes, write_glb
from ikmo.motion_file import MotionFile
from ikmo.skeleton import HUMANML3D

from .test_export_rig import TOL_M, smooth_noise

pytest.importorskip("pygltflib", reason="glTF export needs pygltflib (pip install 'ikmo[export]')")

_COMPONENTS = {5126: np.float32, 5123: np.uint16, 5121: np.uint8, 5125: np.uint32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def parse_glb(data: bytes) -> tuple[dict, bytes]:
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF"
    assert version == 2
    assert length == len(data)
    json_len, json_type = struct.unpack_from("<II", data, 12)
    assert json_type == 0x4E4F534A
    doc = json.loads(data[20 : 20 + json_len])
    bin_off = 20 + json_len
    bin_len, bin_type = struct.unpack_from("<II", data, bin_off)
    assert bin_type == 0x004E4942
    assert bin_off % 4 == 0
    return doc, data[bin_off + 8 : bin_off + 8 + bin_len]


def accessor(doc: dict, blob: bytes, index: int) -> np.ndarray:
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = np.dtype(_COMPONENTS[acc["componentType"]])
    width = _WIDTH[acc["type"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    assert start % dtype.itemsize == 0
    arr = np.frombuffer(blob, dtype=dtype, count=acc["count"] * width, offset=start).reshape(acc["count"], width)
    assert start + arr.nbytes <= view.get("byteOffset", 0) + view["byteLength"]
    return arr


def animated_joint_positions(doc: dict, blob: bytes) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Per key time: world translation of every skin joint, plus each joint's world matrix [T, 4, 4]."""
    nodes = doc["nodes"]
    anim = doc["animations"][0]
    times = None
    tracks: dict[tuple[int, str], np.ndarray] = {}
    for ch in anim["channels"]:
        sampler = anim["samplers"][ch["sampler"]]
        t = accessor(doc, blob, sampler["input"])[:, 0]
        times = t if times is None else times
        np.testing.assert_array_equal(t, times)
        tracks[(ch["target"]["node"], ch["target"]["path"])] = accessor(doc, blob, sampler["output"]).astype(np.float64)
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    n_t = len(times)

    def local(i: int) -> np.ndarray:
        node = nodes[i]
        m = np.tile(np.eye(4), (n_t, 1, 1))
        q = tracks.get((i, "rotation"), np.tile(node.get("rotation", [0, 0, 0, 1]), (n_t, 1)))
        m[:, :3, :3] = Rotation.from_quat(q).as_matrix()
        m[:, :3, 3] = tracks.get((i, "translation"), np.tile(node.get("translation", [0, 0, 0]), (n_t, 1)))
        return m

    cache: dict[int, np.ndarray] = {}

    def world(i: int) -> np.ndarray:
        if i not in cache:
            cache[i] = local(i) if i not in parent else world(parent[i]) @ local(i)
        return cache[i]

    skin = doc["skins"][0]
    mats = [world(j) for j in skin["joints"]]
    return times, np.stack([m[:, :3, 3] for m in mats], axis=1), mats


@pytest.mark.parametrize("key", ["real_joints", "variant_joints"])
def test_real_motion_round_trip(parity, key):
    joints = parity[key]
    doc, blob = parse_glb(glb_bytes(joints))
    assert doc["asset"]["version"] == "2.0"
    times, pos, _ = animated_joint_positions(doc, blob)
    np.testing.assert_allclose(times, np.arange(170) / 20.0, atol=1e-6)
    names = [doc["nodes"][j]["name"] for j in doc["skins"][0]["joints"]]
    assert names == list(HUMANML3D.joint_names)
    err = np.linalg.norm(pos - joints, axis=-1)
    assert err.max() < TOL_M, f"max {err.max():.2e} m"  # the symmetric rest pose: a few mm
    np.testing.assert_allclose(pos, fit_motion(joints).rig.joint_positions(), atol=1e-4)  # the file plays the fitted rig


def test_skin_binds_the_mesh_to_the_moving_joints(parity):
    """Skinning (vertex' = joint world @ inverse bind @ vertex) keeps every bone on its two joints."""
    joints = parity["real_joints"] + smooth_noise(np.random.default_rng(3), (170, 22, 3), 0.01).astype(np.float32)
    doc, blob = parse_glb(glb_bytes(joints))
    _, pos, mats = animated_joint_positions(doc, blob)
    skin = doc["skins"][0]
    ibm = accessor(doc, blob, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
    mesh_node = next(n for n in doc["nodes"] if "skin" in n)
    prim = doc["meshes"][mesh_node["mesh"]]["primitives"][0]
    verts = accessor(doc, blob, prim["attributes"]["POSITION"]).astype(np.float64)
    jnt = accessor(doc, blob, prim["attributes"]["JOINTS_0"])
    wts = accessor(doc, blob, prim["attributes"]["WEIGHTS_0"])
    np.testing.assert_allclose(wts.sum(1), 1.0, atol=1e-6)
    acc = doc["accessors"][prim["attributes"]["POSITION"]]
    np.testing.assert_allclose(acc["min"], verts.min(0), atol=1e-6)
    np.testing.assert_allclose(acc["max"], verts.max(0), atol=1e-6)
    # The bind pose is frame 0's rest skeleton: each bind matrix inverts its joint's bind translation.
    frame = 123
    owner = jnt[:, 0]
    homo = np.column_stack([verts, np.ones(len(verts))])
    skinned = np.einsum("nij,nj->ni", np.stack([mats[j][frame] @ ibm[j] for j in owner]), homo)[:, :3]
    # Every vertex stays within its bone's envelope around the fitted joints of that frame.
    fitted_pos = pos[frame]
    parents = np.array(HUMANML3D.parents)
    for j in range(22):
        sel = owner == j
        if not sel.any():
            continue
        kids = [c for c in range(22) if parents[c] == j] or [j]
        reach = max(np.linalg.norm(fitted_pos[c] - fitted_pos[j]) for c in kids) + 0.07
        assert np.linalg.norm(skinned[sel] - fitted_pos[j], axis=1).max() <= reach + 1e-6


def test_library_reads_it_and_fps_is_kept(parity, tmp_path):
    import pygltflib

    path = tmp_path / "m.glb"
    write_glb(MotionFile(joints=parity["real_joints"][:30], fps=30.0, text="a person waves"), path)
    g = pygltflib.GLTF2.load(str(path))
    assert len(g.skins[0].joints) == 22
    assert g.animations[0].name == "a person waves"
    doc, blob = parse_glb(path.read_bytes())
    times, _, _ = animated_joint_positions(doc, blob)
    np.testing.assert_allclose(times[-1], 29 / 30.0, atol=1e-6)
