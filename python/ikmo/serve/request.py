"""What a client sends to ``POST /jobs`` and ``POST /generate``: a MotionSpec and the
sampling options of ``ikmo generate``'s flags, with the same names and defaults."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ikmo.errors import SpecError
from ikmo.pipeline import GenerationOptions
from ikmo.schedules import DEFAULT_SCHEDULE, SCHEDULES, get_schedule
from ikmo.smoothing import SMOOTHING
from ikmo.spec import MotionSpec

MAX_SAMPLES = 16  # motions per request: a bigger batch would hold the queue for minutes
MAX_IMAGES = 16


class ImageKeyframe(BaseModel):
    """A photo to estimate a keyframe pose from (the Blender add-on sends the file's bytes)."""

    model_config = ConfigDict(extra="forbid")

    frame: int = Field(..., ge=0, description="model frame (20 fps)")
    name: str = Field("image.jpg", min_length=1, max_length=200, description="the file's name; its suffix picks the decoder")
    data: str = Field(..., description="the image file, base64")

    def decoded(self) -> bytes:
        import base64
        import binascii

        try:
            return base64.b64decode(self.data, validate=True)
        except (binascii.Error, ValueError) as e:
            raise SpecError(f"images: {self.name} at frame {self.frame}: data is not base64 ({e})") from None

    def write(self, folder: Path) -> Path:
        """The image as a file in ``folder`` under its own name (a path never leaves it)."""
        path = Path(folder) / f"{self.frame}_{Path(self.name).name or 'image'}"
        path.write_bytes(self.decoded())
        return path


class GenerateRequest(BaseModel):
    """A spec and how to sample it. A body without a ``spec`` key is taken as the spec itself."""

    model_config = ConfigDict(extra="forbid")

    spec: dict[str, Any]
    samples: int = Field(1, ge=1, le=MAX_SAMPLES, description="motions; sample i has seed seed + i")
    seed: int = Field(0, ge=0, lt=2**63)
    schedule: str = Field(DEFAULT_SCHEDULE, description=f"named schedule: {', '.join(SCHEDULES)}")
    steps: int | None = Field(None, ge=1, le=1000, description="sampler steps; null: the schedule's (1000: the full chain)")
    guidance_scale: float = Field(2.5, ge=0.0, le=20.0)
    tau: float | None = Field(None, gt=0.0, le=1000.0, description="Motion Optimization strength")
    controlnet: bool = True
    optimization: bool = True
    foot_plant: bool = True
    foot_cleanup: bool = True
    smoothing: float = Field(SMOOTHING, ge=0.0, le=1e4, description="finishing: λ of the jitter removal and of the legs' smoothing after the foot clean-up (0: both off)")
    images: list[ImageKeyframe] = Field(default_factory=list, max_length=MAX_IMAGES, description="keyframes from photos")

    @field_validator("schedule")
    @classmethod
    def _known_schedule(cls, name: str) -> str:
        return get_schedule(name).name

    @classmethod
    def parse(cls, body: Any) -> tuple[GenerateRequest, MotionSpec]:
        """The request and its validated spec; a :class:`SpecError` names the wrong field."""
        if not isinstance(body, dict):
            raise SpecError(f"request body: expected a JSON object (a MotionSpec, or {{'spec': ..., options}}), got {type(body).__name__}")
        if "spec" not in body:
            body = {"spec": body}
        try:
            request = cls.model_validate(body)
        except ValidationError as e:
            problems = "; ".join(f"{'.'.join(str(p) for p in err['loc'])}: {err['msg']}" for err in e.errors())
            raise SpecError(f"request: {problems}") from None
        for image in request.images:
            image.decoded()  # bad base64 is the request's fault: answer 422 now, not from the queue
        return request, MotionSpec.from_data(request.spec, where="request spec")

    def with_images(self, spec: MotionSpec) -> MotionSpec:
        """``spec`` with the image keyframes estimated and placed (as ``ikmo generate
        --spec S --keyframe photo@F`` does); slow (a pose estimator), so run in the worker."""
        if not self.images:
            return spec
        import tempfile

        from ikmo.agents.keyframes import KeyframeRequest, add_keyframes

        with tempfile.TemporaryDirectory(prefix="ikmo-serve-") as folder:
            requests = [KeyframeRequest(source=str(image.write(Path(folder))), frame=image.frame) for image in self.images]
            return add_keyframes(spec, requests)

    def options(self, *, callback: Any = None) -> GenerationOptions:
        from dataclasses import replace

        from ikmo.generate import options_from_flags

        opts = options_from_flags(
            steps=self.steps, guidance_scale=self.guidance_scale, seed=self.seed, controlnet=self.controlnet,
            optimization=self.optimization, tau=self.tau, progress=False, foot_plant=self.foot_plant,
            foot_cleanup=self.foot_cleanup, schedule=self.schedule, smoothing=self.smoothing,
        )
        return replace(opts, callback=callback)
