"""What an evaluation runs: the protocol (how many motions, steps, replications, seeds) and
the methods (the full model, its ablations, the rotation study).

Two protocols are named:

* ``paper`` — the field's: up to 1000 test motions per replication, 20 replications, the full
  1000-step chain, multimodality over 100 texts × 30 samples. Hours on a GPU.
* ``cpu`` — what fits a 2-core CPU in under 30 minutes for every method at all five levels
  (``benchmarks/eval_throughput.py`` measures it): 32 test motions spread evenly over the
  split (one R-precision batch per level), 10 sampling steps with the Motion Optimization
  schedule of ``ikmo generate`` (a respaced step runs the iterations of every original step it
  spans, and the final refinement is the same whatever the sampler), one replication,
  multimodality over 4 texts × 4 samples of the full model. Everything it changes is recorded
  in ``results.json``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from ikmo.control import SPARSITY_LEVELS


@dataclass(frozen=True)
class EvalProtocol:
    """Settings of one evaluation run."""

    name: str = "cpu"
    motions: int | None = 32  # test motions per replication (None: all); spread evenly over the split
    first: bool = False  # take the first ``motions`` test motions instead (``--limit``)
    levels: tuple[str, ...] = SPARSITY_LEVELS
    replications: int = 1
    steps: int | None = 10  # sampling steps (None: the full chain)
    eta: float = 1.0
    guidance_scale: float = 2.5
    guidance: dict[str, Any] = field(default_factory=dict)  # GuidanceConfig overrides (none: what `ikmo generate` uses)
    batch_size: int = 80  # motions per generate() call
    r_precision_batch: int = 32
    diversity_pairs: int = 300
    mm_motions: int = 4  # multimodality: texts (0: off)
    mm_repeats: int = 4  # samples per text
    mm_pairs: int = 10  # pairs per text (capped at the repeats)
    mm_level: str = "1"
    mm_methods: tuple[str, ...] = ("ours",)
    rotation_degrees: float = 15.0  # eval pose rotations (the rotation study)
    seed: int = 0

    def __post_init__(self) -> None:
        from ikmo.control import frames_for_level

        if self.motions is not None and self.motions < 2:
            raise ValueError(f"motions: need at least 2 test motions, got {self.motions}")
        if self.replications < 1:
            raise ValueError(f"replications: must be at least 1, got {self.replications}")
        if self.batch_size < 1 or self.r_precision_batch < 2:
            raise ValueError("batch_size must be >= 1 and r_precision_batch >= 2")
        if not self.levels:
            raise ValueError("levels: need at least one sparsity level")
        for level in (*self.levels, self.mm_level):
            frames_for_level(level, 196)  # raises on a malformed level
        if self.mm_motions and self.mm_level not in self.levels:
            raise ValueError(f"mm_level: {self.mm_level!r} must be one of the evaluated levels {list(self.levels)}")
        if self.mm_motions and self.mm_repeats < 2:
            raise ValueError(f"mm_repeats: multimodality needs at least 2 samples per text, got {self.mm_repeats}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["levels"] = list(self.levels)
        d["mm_methods"] = list(self.mm_methods)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EvalProtocol:
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"protocol: unknown keys {sorted(unknown)}")
        d = dict(d)
        for k in ("levels", "mm_methods"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)

    def with_overrides(self, **kw: Any) -> EvalProtocol:
        return replace(self, **{k: v for k, v in kw.items() if v is not None})


PROTOCOLS: dict[str, EvalProtocol] = {
    "cpu": EvalProtocol(),
    "paper": EvalProtocol(
        name="paper", motions=1000, replications=20, steps=None, guidance={}, batch_size=32,
        mm_motions=100, mm_repeats=30, mm_pairs=10,
    ),
}


@dataclass(frozen=True)
class Method:
    """One row of the tables: which weights, which stages, whether eval poses are rotated."""

    key: str
    label: str
    variant: str | None = None  # a stored ControlNet variant of the checkpoint
    use_controlnet: bool = True
    optimization: str | None = "ikmo"  # "ikmo", "joints" (OmniControl's loss) or None
    eval_rotations: bool = False
    condition: str = "Pelvis+Keyframes"
    guidance: dict[str, Any] = field(default_factory=dict)  # GuidanceConfig overrides of this method
    foot_plant: bool = True  # the sampler's foot-planting stage (ikmo.diffusion.foot_plant)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


OURS = Method("ours", "Ours (w/ rotations)")
ABLATIONS: dict[str, Method] = {
    "none": OURS,
    "no-optimization": Method("no-optimization", "w/o Motion Optimization", optimization=None),
    "no-controlnet": Method("no-controlnet", "w/o Motion ControlNet", use_controlnet=False),
    "no-foot-plant": Method("no-foot-plant", "w/o foot planting", foot_plant=False),
    # OmniControl's own guidance: its variance floor, its schedule (the last step is one more of
    # its late steps, no separate refinement), no temporal smoothing of the updates, no retries.
    "single-mechanism": Method("single-mechanism", "Single mechanism (OmniControl-style)", variant="single", optimization="joints",
                               guidance={"min_variance": 0.01, "smooth_frames": 0.0, "final_iters": 500, "retry_rounds": 0}),
}
ROTATION_STUDY: tuple[Method, ...] = (
    Method("ours+rot", "Ours (w/ rotations)", eval_rotations=True),
    Method("no-rotation", "Ours (w/o rotations)", variant="no-rotation"),
    Method("no-rotation+rot", "Ours (w/o rotations)", variant="no-rotation", eval_rotations=True),
)
ALL_METHODS: dict[str, Method] = {m.key: m for m in (*ABLATIONS.values(), *ROTATION_STUDY)}


def select_methods(ablations: list[str] | None, rotations: bool) -> list[Method]:
    """The methods of a run: the named ablations (default: all four) plus, with
    ``rotations``, the rotation study (the model trained without rotations, and both models
    under rotated evaluation poses)."""
    names = list(ablations) if ablations else list(ABLATIONS)
    unknown = [n for n in names if n not in ABLATIONS]
    if unknown:
        raise ValueError(f"--ablation: unknown {', '.join(unknown)}; choose from {', '.join(ABLATIONS)}")
    methods = [ABLATIONS[n] for n in dict.fromkeys(names)]
    if rotations:
        if OURS not in methods:
            methods.insert(0, OURS)
        methods += list(ROTATION_STUDY)
    return methods
