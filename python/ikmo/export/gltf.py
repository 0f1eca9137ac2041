"""glTF 2.0 (binary ``.glb``) export: a skinned skeleton with per-joint rotation and root translation keys.

glTF's axes are HumanML3D's (Y up, metres, the asset faces +Z, its left is +X), so no axis
change happens here; importers such as Blender's convert to their own axes. The mesh is one
octahedral "bone" per joint, bound rigidly to it, so any viewer shows the skeleton move.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ikmo.errors import MissingResourceError
from ikmo.export.common import FittedMotion, as_fitted
from ikmo.export.rig import matrix_to_quaternion
from ikmo.utils.atomic import write_bytes_atomic

_FLOAT = 5126
_USHORT = 5123
_ARRAY_BUFFER = 34962
_LEAF_BONE_M = 0.06


def _pygltflib() -> Any:
    try:
        import pygltflib
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise MissingResourceError("glTF export needs pygltflib: pip install 'ikmo[export]' (or pygltflib)") from e
    return pygltflib


def _bone_mesh(head: np.ndarray, tail: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat-shaded octahedron from ``head`` to ``tail``: (positions [24, 3], normals [24, 3])."""
    axis = tail - head
    length = float(np.linalg.norm(axis))
    d = axis / length
    helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    a = np.cross(d, helper)
    a /= np.linalg.norm(a)
    b = np.cross(d, a)
    mid = head + 0.2 * axis
    r = 0.1 * length
    ring = [mid + r * a, mid + r * b, mid - r * a, mid - r * b]
    tris = []
    for i in range(4):
        p, q = ring[i], ring[(i + 1) % 4]
        tris.append((head, q, p))
        tris.append((tail, p, q))
    pos = np.array([v for tri in tris for v in tri])
    normals = []
    for tri in tris:
        n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        n /= np.linalg.norm(n)
        normals += [n, n, n]
    return pos, np.array(normals)


class _Buffer:
    """Collects typed arrays into one binary chunk, 4-byte aligned, and makes their accessors."""

    def __init__(self, g: Any, lib: Any):
        self.g, self.lib, self.blob = g, lib, bytearray()

    def add(self, arr: np.ndarray, kind: str, component: int = _FLOAT, target: int | None = None, minmax: bool = False) -> int:
        dtype = np.float32 if component == _FLOAT else np.uint16
        data = np.ascontiguousarray(arr, dtype=dtype)
        while len(self.blob) % 4:
            self.blob.append(0)
        view = self.lib.BufferView(buffer=0, byteOffset=len(self.blob), byteLength=data.nbytes, target=target)
        self.blob += data.tobytes()
        self.g.bufferViews.append(view)
        count = data.shape[0]
        acc = self.lib.Accessor(bufferView=len(self.g.bufferViews) - 1, componentType=component, count=count, type=kind)
        if minmax:
            flat = data.reshape(count, -1)
            acc.min = [float(x) for x in flat.min(axis=0)]
            acc.max = [float(x) for x in flat.max(axis=0)]
        self.g.accessors.append(acc)
        return len(self.g.accessors) - 1


def glb_bytes(source: FittedMotion | Any, **fit_kwargs: Any) -> bytes:
    """The ``.glb`` file of a motion (a :class:`FittedMotion`, ``MotionFile`` or joints array)."""
    lib = _pygltflib()
    fitted = as_fitted(source, **fit_kwargs)
    rig = fitted.rig
    skel = rig.skeleton
    n = skel.n_joints
    bind_root = rig.root_positions[0]
    rest = rig.rest_positions() + bind_root  # bind pose: the rest pose standing where frame 0 starts

    g = lib.GLTF2(asset=lib.Asset(generator="ikmo", version="2.0"))
    buf = _Buffer(g, lib)

    # Joint nodes 0..n-1 in skeleton order; the root carries the bind translation.
    for j in range(n):
        node = lib.Node(name=skel.joint_names[j], children=skel.children(j))
        node.translation = [float(x) for x in (bind_root if skel.parents[j] < 0 else rig.offsets[j])]
        g.nodes.append(node)

    # One octahedral bone per joint, skinned rigidly to the bone's parent joint (leaves: to themselves).
    positions, normals, joint_ids = [], [], []
    for j in range(n):
        p = skel.parents[j]
        if p >= 0:
            head, tail, owner = rest[p], rest[j], p
            if np.linalg.norm(tail - head) < 1e-6:
                continue
        else:
            continue
        pos, nrm = _bone_mesh(head, tail)
        positions.append(pos)
        normals.append(nrm)
        joint_ids.append(np.full(len(pos), owner))
    for j in range(n):
        if skel.children(j):
            continue
        d = rig.offsets[j] / max(float(np.linalg.norm(rig.offsets[j])), 1e-9)
        pos, nrm = _bone_mesh(rest[j], rest[j] + d * _LEAF_BONE_M)
        positions.append(pos)
        normals.append(nrm)
        joint_ids.append(np.full(len(pos), j))
    positions_a = np.concatenate(positions)
    joints_a = np.zeros((len(positions_a), 4), np.uint16)
    joints_a[:, 0] = np.concatenate(joint_ids)
    weights_a = np.zeros((len(positions_a), 4), np.float32)
    weights_a[:, 0] = 1.0

    attrs = lib.Attributes(
        POSITION=buf.add(positions_a, "VEC3", target=_ARRAY_BUFFER, minmax=True),
        NORMAL=buf.add(np.concatenate(normals), "VEC3", target=_ARRAY_BUFFER),
        JOINTS_0=buf.add(joints_a, "VEC4", component=_USHORT, target=_ARRAY_BUFFER),
        WEIGHTS_0=buf.add(weights_a, "VEC4", target=_ARRAY_BUFFER),
    )
    g.materials.append(
        lib.Material(name="ikmo_bone", pbrMetallicRoughness=lib.PbrMetallicRoughness(baseColorFactor=[0.55, 0.4, 0.85, 1.0], metallicFactor=0.0, roughnessFactor=0.6))
    )
    g.meshes.append(lib.Mesh(name="ikmo_bones", primitives=[lib.Primitive(attributes=attrs, material=0)]))

    ibm = np.tile(np.eye(4), (n, 1, 1))
    ibm[:, :3, 3] = -rest  # bind transforms are pure translations (rest rotations are the identity)
    ibm_acc = buf.add(np.swapaxes(ibm, 1, 2).reshape(n, 16), "MAT4")  # glTF matrices are column-major
    g.skins.append(lib.Skin(name="ikmo_skeleton", joints=list(range(n)), skeleton=0, inverseBindMatrices=ibm_acc))
    g.nodes.append(lib.Node(name="ikmo_bones", mesh=0, skin=0))

    # Animation: one time base, root translation, every joint's local rotation.
    times = np.arange(rig.frames, dtype=np.float64) / fitted.fps
    t_acc = buf.add(times, "SCALAR", minmax=True)
    anim = lib.Animation(name=(fitted.text or "ikmo motion")[:200])
    anim.samplers.append(lib.AnimationSampler(input=t_acc, output=buf.add(rig.root_positions, "VEC3"), interpolation="LINEAR"))
    anim.channels.append(lib.AnimationChannel(sampler=0, target=lib.AnimationChannelTarget(node=0, path="translation")))
    quats = matrix_to_quaternion(rig.local_rotations)  # [T, J, 4] x, y, z, w
    for j in range(n):
        anim.samplers.append(lib.AnimationSampler(input=t_acc, output=buf.add(quats[:, j], "VEC4"), interpolation="LINEAR"))
        anim.channels.append(lib.AnimationChannel(sampler=len(anim.samplers) - 1, target=lib.AnimationChannelTarget(node=j, path="rotation")))
    g.animations.append(anim)

    g.scenes.append(lib.Scene(name="ikmo", nodes=[0, n]))
    g.scene = 0
    g.buffers.append(lib.Buffer(byteLength=len(buf.blob)))
    g.set_binary_blob(bytes(buf.blob))
    parts = g.save_to_bytes()  # pygltflib returns the GLB as a list of chunks
    return b"".join(parts) if isinstance(parts, list) else bytes(parts)


def write_glb(source: FittedMotion | Any, path: str | Path, **fit_kwargs: Any) -> FittedMotion:
    """Write a motion as ``.glb`` (atomically); returns the fit so callers can report its error."""
    fitted = as_fitted(source, **fit_kwargs)
    write_bytes_atomic(path, glb_bytes(fitted))
    return fitted
