"""Evaluation: the text-to-motion evaluator, the field's metrics, control metrics, the paper's tables.

* :class:`Evaluator`, :func:`load_evaluator`, :func:`load_t2m`, :func:`train_evaluator`: the
  text-to-motion evaluator (ours, trained on any dataset, or the original T2M checkpoint).
* :mod:`ikmo.eval.metrics`: FID, R-precision, matching score, diversity, multimodality.
* :mod:`ikmo.eval.controls`: control signals from real motions; Traj/Loc/Avg.err, Pose Dist.
* :func:`evaluate`, :func:`write_results`, :func:`paper_tables`: the whole run and its files.

Names are imported on first use, so ``import ikmo.eval`` (and the CLI) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Evaluator": "ikmo.eval.evaluator",
    "EvaluatorConfig": "ikmo.eval.evaluator",
    "load_evaluator": "ikmo.eval.evaluator",
    "load_t2m": "ikmo.eval.evaluator",
    "find_evaluator": "ikmo.eval.evaluator",
    "train_evaluator": "ikmo.eval.train",
    "EvaluatorTrainConfig": "ikmo.eval.train",
    "EvalProtocol": "ikmo.eval.protocol",
    "PROTOCOLS": "ikmo.eval.protocol",
    "select_methods": "ikmo.eval.protocol",
    "evaluate": "ikmo.eval.runner",
    "write_results": "ikmo.eval.report",
    "paper_tables": "ikmo.eval.tables",
    "load_results": "ikmo.eval.tables",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ikmo.eval' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + list(_EXPORTS))


__all__ = sorted(_EXPORTS)
