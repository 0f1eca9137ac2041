"""Motion data: HumanML3D / KIT-ML folders, the mocap → HumanML3D converter, the open corpora.

* :class:`MotionDataset`, :func:`collate_motions`: a HumanML3D-style folder as a torch dataset.
* :func:`convert`: BVH, ASF/AMC or ``.npy`` joints → a HumanML3D-style folder.
* :func:`prepare`: the shared open (and Bandai-Namco) corpora → folders in the cache.
* :func:`read_bvh`, :func:`read_amc`, :func:`read_asf`: the readers; :mod:`ikmo.data.joint_maps`:
  built-in and user joint maps.

Names are imported on first use, so ``import ikmo.data`` (and the CLI) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "MotionDataset": "ikmo.data.dataset",
    "collate_motions": "ikmo.data.dataset",
    "convert": "ikmo.data.converter",
    "ConvertConfig": "ikmo.data.converter",
    "ConvertReport": "ikmo.data.converter",
    "load_joints": "ikmo.data.converter",
    "prepare": "ikmo.data.corpora",
    "read_bvh": "ikmo.data.bvh",
    "parse_bvh": "ikmo.data.bvh",
    "read_amc": "ikmo.data.asfamc",
    "read_asf": "ikmo.data.asfamc",
    "MocapClip": "ikmo.data.mocap",
    "JointMap": "ikmo.data.joint_maps",
    "BUILTIN_MAPS": "ikmo.data.joint_maps",
    "load_map": "ikmo.data.joint_maps",
    "retarget_clip": "ikmo.data.retarget",
    "RetargetOptions": "ikmo.data.retarget",
    "mean_std": "ikmo.data.stats",
    "plot_joints": "ikmo.data.plot",
    "plot_clip": "ikmo.data.plot",
}

if TYPE_CHECKING:
    from ikmo.data.asfamc import read_amc, read_asf
    from ikmo.data.bvh import parse_bvh, read_bvh
    from ikmo.data.converter import ConvertConfig, ConvertReport, convert, load_joints
    from ikmo.data.corpora import prepare
    from ikmo.data.dataset import MotionDataset, collate_motions
    from ikmo.data.joint_maps import BUILTIN_MAPS, JointMap, load_map
    from ikmo.data.mocap import MocapClip
    from ikmo.data.plot import plot_clip, plot_joints
    from ikmo.data.retarget import RetargetOptions, retarget_clip
    from ikmo.data.stats import mean_std


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ikmo.data' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + list(_EXPORTS))


__all__ = [
    "BUILTIN_MAPS",
    "ConvertConfig",
    "ConvertReport",
    "JointMap",
    "MocapClip",
    "MotionDataset",
    "RetargetOptions",
    "collate_motions",
    "convert",
    "load_joints",
    "load_map",
    "mean_std",
    "parse_bvh",
    "plot_clip",
    "plot_joints",
    "prepare",
    "read_amc",
    "read_asf",
    "read_bvh",
    "retarget_clip",
]
