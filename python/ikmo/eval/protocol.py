"""What an evaluation runs: the protocol (how many motions, levels, seeds, steps) and the
methods (the full model, its ablations, the rotation study).

Four protocols are named:

* ``default`` — the instrument every model change is judged with; fits 60 minutes on a
  2-core CPU for the four methods: 80 test motions per level, drawn stratified by source and
  at most one per take, levels 5 frames, every 10th frame and 25 % (the in-betweening
  settings; 1 frame is ambiguous), 3 seeds (paired: every method gets the same windows,
  control frames and initial noise per seed), the default schedule of ``ikmo generate``
  (:mod:`ikmo.schedules`: 8 sampler steps; ``--schedule full`` measures the 100-step
  one).
* ``quick`` — a development check in under 5 minutes: 16 motions, levels 5 and 25 %, 1 seed.
* ``full`` — every test motion, the paper's five levels and every 10th frame, 3 seeds;
  resumable (finished shards are kept).
* ``paper`` — the field's protocol: every test motion, 20 seeds, the full 1000-step chain,
  multimodality over 100 texts × 30 samples. Hours on a GPU (``torchrun`` shards it).

Everything a protocol sets is recorded in ``results.json``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from ikmo.control import SPARSITY_LEVELS
from ikmo.schedules import DEFAULT_SCHEDULE, SCHEDULES
from ikmo.smoothing import SMOOTHING, check_strength

#: What ``ikmo generate`` samples with: the protocols measure the motion users receive.
_GENERATE = SCHEDULES[DEFAULT_SCHEDULE]


@dataclass(frozen=True)
class EvalProtocol:
    """Settings of one evaluation run."""

    name: str = "default"
    motions: int | None = 80  # test motions per level (None: all); stratified by source, one per take
    first: bool = False  # take the first ``motions`` test motions instead (``--limit``)
    levels: tuple[str, ...] = ("5", "every10", "25%")
    seeds: int = 3  # paired seeds: windows, control frames and noise drawn anew per seed
    steps: int | None = _GENERATE.steps  # sampling steps (None: the full chain)
    eta: float = 1.0
    guidance_scale: float = 2.5
    cfg_min_t: int = _GENERATE.cfg_min_t  # classifier-free guidance on the steps with t >= this only
    smoothing: float = SMOOTHING  # finishing's jitter removal, λ (ikmo.smoothing; 0: off)
    # GuidanceConfig overrides: those of ``ikmo generate``'s default schedule ({}: GuidanceConfig's defaults).
    guidance: dict[str, Any] = field(default_factory=lambda: dict(_GENERATE.guidance))
    batch_size: int = 40  # motions per shard (one generate() call)
    r_precision_batch: int = 32
    diversity_pairs: int = 300
    mm_motions: int = 4  # multimodality: texts (0: off)
    mm_repeats: int = 4  # samples per text
    mm_pairs: int = 10  # pairs per text (capped at the repeats)
    mm_level: str = "5"
    mm_methods: tuple[str, ...] = ("ours",)
    rotation_degrees: float = 15.0  # eval pose rotations (the rotation study)
    bootstrap: int = 1000  # resamples of the motions for per-motion metrics' intervals and tests
    bootstrap_sets: int = 200  # ... for FID, KID and diversity (each resample recomputes them)
    seed: int = 0
    # The test motions' sources (``ItemInfo.source``: bandai2, cmu, ...) a run keeps; empty: all.
    # ``exclude_sources`` drops sources: a model trained without one is judged on it alone.
    sources: tuple[str, ...] = ()
    exclude_sources: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        from ikmo.control import frames_for_level

        if self.motions is not None and self.motions < 2:
            raise ValueError(f"motions: need at least 2 test motions, got {self.motions}")
        if self.seeds < 1:
            raise ValueError(f"seeds: must be at least 1, got {self.seeds}")
        if self.batch_size < 1 or self.r_precision_batch < 2:
            raise ValueError("batch_size must be >= 1 and r_precision_batch >= 2")
        if self.bootstrap < 10 or not 10 <= self.bootstrap_sets <= self.bootstrap:
            raise ValueError(f"bootstrap: need 10 <= bootstrap_sets ({self.bootstrap_sets}) <= bootstrap ({self.bootstrap})")
        if not self.levels:
            raise ValueError("levels: need at least one sparsity level")
        if len(set(self.levels)) != len(self.levels):
            raise ValueError(f"levels: each level once, got {list(self.levels)}")
        if both := sorted(set(self.sources) & set(self.exclude_sources)):
            raise ValueError(f"sources: {both} both kept and excluded")
        check_strength(self.smoothing, "protocol smoothing")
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
        d["sources"], d["exclude_sources"] = list(self.sources), list(self.exclude_sources)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EvalProtocol:
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"protocol: unknown keys {sorted(unknown)}")
        d = dict(d)
        d.setdefault("smoothing", 0.0)  # results made before the jitter removal existed
        for k in ("levels", "mm_methods", "sources", "exclude_sources"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)

    def with_overrides(self, **kw: Any) -> EvalProtocol:
        return replace(self, **{k: v for k, v in kw.items() if v is not None})


PROTOCOLS: dict[str, EvalProtocol] = {
    "default": EvalProtocol(),
    "quick": EvalProtocol(name="quick", motions=16, levels=("5", "25%"), seeds=1, mm_motions=0, mm_level="5"),
    "full": EvalProtocol(name="full", motions=None, levels=(*SPARSITY_LEVELS, "every10")),
    "paper": EvalProtocol(
        name="paper", motions=None, levels=SPARSITY_LEVELS, seeds=20, steps=None, guidance={}, cfg_min_t=0, batch_size=32,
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
#: The methods of a default run: the full model, each mechanism alone, and OmniControl's.
DEFAULT_ABLATIONS = ("none", "no-optimization", "no-controlnet", "single-mechanism")
ROTATION_STUDY: tuple[Method, ...] = (
    Method("ours+rot", "Ours (w/ rotations)", eval_rotations=True),
    Method("no-rotation", "Ours (w/o rotations)", variant="no-rotation"),
    Method("no-rotation+rot", "Ours (w/o rotations)", variant="no-rotation", eval_rotations=True),
)
ALL_METHODS: dict[str, Method] = {m.key: m for m in (*ABLATIONS.values(), *ROTATION_STUDY)}


def select_methods(ablations: list[str] | None, rotations: bool) -> list[Method]:
    """The methods of a run: the named ablations (default: :data:`DEFAULT_ABLATIONS`) plus, with
    ``rotations``, the rotation study (the model trained without rotations, and both models
    under rotated evaluation poses)."""
    names = list(ablations) if ablations else list(DEFAULT_ABLATIONS)
    unknown = [n for n in names if n not in ABLATIONS]
    if unknown:
        raise ValueError(f"--ablation: unknown {', '.join(unknown)}; choose from {', '.join(ABLATIONS)}")
    methods = [ABLATIONS[n] for n in dict.fromkeys(names)]
    if rotations:
        if OURS not in methods:
            methods.insert(0, OURS)
        methods += list(ROTATION_STUDY)
    return methods
