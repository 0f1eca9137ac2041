"""Planning over any OpenAI-compatible chat endpoint, with every answer validated.

The model is asked for a :class:`~ikmo.agents.planner.PlanDraft` as JSON and constrained to its
JSON Schema where the server can do that: OpenAI's ``response_format={"type": "json_schema"}``,
or llama.cpp's ``{"type": "json_object", "schema": ...}`` when a server refuses the first. The
schema's trajectory part *is* the MotionSpec's (the same pydantic models); poses are not asked
for — a language model cannot see pixels, so poses come from the estimators and the draft only
says which pose happens when.

Whatever comes back is parsed, repaired where the fix is unambiguous (code fences, trailing
commas, type aliases such as ``"s-curve"``, numbers written as strings, out-of-range lengths
and frames), validated, and composed into a MotionSpec. If that still fails, the model is told
the reason and asked once more; then the answer is rejected with the reason
(:class:`LLMOutputError`). Configuration comes from arguments or the environment:
``IKMO_LLM_BASE_URL`` (or ``OPENAI_BASE_URL``), ``IKMO_LLM_API_KEY`` (or ``OPENAI_API_KEY``;
local servers need none) and ``IKMO_LLM_MODEL`` (default: the first model the server lists).
"""

from __future__ import annotations

import copy
import json
import os
import re
from dataclasses import dataclass, field
from typing import Any, Literal

from pydantic import ValidationError

from ikmo.agents.planner import PlanDraft, PlanInputs, compose_spec, make_prompt
from ikmo.agents.poses import ALIASES, names
from ikmo.errors import MissingResourceError, SpecError
from ikmo.spec import MAX_FRAMES, MotionSpec, format_validation_error

Structured = Literal["auto", "json_schema", "json_object", "none"]


class LLMOutputError(SpecError):
    """The model's answer could not be turned into a valid MotionSpec."""

    def __init__(self, message: str, raw: str = "") -> None:
        super().__init__(message)
        self.raw = raw


@dataclass
class LLMConfig:
    base_url: str | None = None
    api_key: str | None = None
    model: str | None = None
    structured: Structured = "auto"
    temperature: float = 0.0
    max_tokens: int = 700
    timeout: float = 300.0
    repair_rounds: int = 1

    def resolved(self) -> LLMConfig:
        c = copy.copy(self)
        c.base_url = c.base_url or os.environ.get("IKMO_LLM_BASE_URL") or os.environ.get("OPENAI_BASE_URL")
        c.api_key = c.api_key or os.environ.get("IKMO_LLM_API_KEY") or os.environ.get("OPENAI_API_KEY") or "not-needed"
        c.model = c.model or os.environ.get("IKMO_LLM_MODEL")
        if not c.base_url:
            raise MissingResourceError("no LLM endpoint: pass --llm-base-url URL or set IKMO_LLM_BASE_URL (e.g. http://127.0.0.1:8080/v1)")
        return c


def llm_schema() -> dict[str, Any]:
    """PlanDraft's JSON Schema, shaped for constrained decoding: discriminators required and first,
    lists and strings bounded (small models otherwise ramble), planner notes left out."""
    schema = PlanDraft.model_json_schema()
    schema["properties"].pop("notes", None)
    for d in schema.get("$defs", {}).values():
        props = d.get("properties", {})
        for key in ("type", "kind"):
            if key in props and "const" in props[key]:
                d["properties"] = {key: props[key], **{k: v for k, v in props.items() if k != key}}
                d["required"] = [key] + [r for r in d.get("required", []) if r != key]
        for name in ("start", "heading", "height", "follow_keyframe_heights"):
            if d.get("title") == "SegmentTrajectory":
                d["properties"].pop(name, None)
        if "segments" in props:
            props["segments"]["maxItems"] = 6
        if "points" in props and d.get("title") == "Polyline":
            props["points"]["maxItems"] = 8
        if "description" in props:
            props["description"] = {"anyOf": [{"type": "string", "maxLength": 120}, {"type": "null"}], "default": None}
    schema["properties"]["prompt"]["maxLength"] = 300
    schema["properties"]["keyframes"]["maxItems"] = 12
    schema["properties"]["questions"] = {"type": "array", "items": {"type": "string", "maxLength": 200}, "maxItems": 3}
    return schema


SYSTEM_PROMPT = """You plan human motions for a motion generator. Reply with one JSON object only.
Fields:
- "prompt": the motion as one short sentence, like "a person walks in a circle and kicks".
- "length": number of frames at 20 fps (at most 196; 196 frames = 9.8 seconds).
- "trajectory": the pelvis path, or null if the person stays in place. {"kind": "segments", "segments": [...]}
  Segment types (metres, degrees; each starts where the previous ended):
  {"type": "line", "length": 3}, {"type": "circle", "radius": 2, "direction": "left"},
  {"type": "arc", "radius": 1, "angle": 90, "direction": "right"}, {"type": "s_curve", "length": 4},
  {"type": "polyline", "points": [[0, 2], [2, 2]]}, {"type": "hold", "duration": 2} (stand still).
  Optional per segment: "speed" (m/s, walking is 1.2) or "duration" (seconds).
- "keyframes": poses at frames: {"source": "<one of the user's keyframe sources or pose:NAME>", "frame": 40}.
  Library poses: {library}.
- "questions": what you must ask the user first (empty list if nothing is missing).
Example: {"prompt": "a person walks in a circle and kicks", "length": 196, "trajectory": {"kind": "segments", "segments": [{"type": "circle", "radius": 2}]}, "keyframes": [{"source": "pose:kick-right", "frame": 100}], "questions": []}"""


def system_prompt(inputs: PlanInputs) -> str:
    text = SYSTEM_PROMPT.replace("{library}", ", ".join(f"pose:{n}" for n in names()))
    if inputs.keyframes:
        lines = [f"- {k.source}" + (f" (at frame {k.frame})" if k.frame is not None else " (frame not given)") for k in inputs.keyframes]
        text += "\nThe user's keyframe sources:\n" + "\n".join(lines)
    return text


_TYPE_ALIASES = {
    "s-curve": "s_curve", "scurve": "s_curve", "s curve": "s_curve", "s": "s_curve", "straight": "line",
    "forward": "line", "stand": "hold", "wait": "hold", "stop": "hold", "turn": "arc", "path": "polyline",
}  # fmt: skip


@dataclass
class Repair:
    data: Any
    notes: list[str] = field(default_factory=list)


def extract_json(text: str) -> Any:
    """The JSON object in a model's reply (code fences, prose around it and trailing commas tolerated)."""
    t = text.strip()
    fence = re.search(r"```(?:json)?\s*(.*?)```", t, flags=re.S)
    if fence:
        t = fence.group(1)
    start = t.find("{")
    if start < 0:
        raise LLMOutputError("the model's reply holds no JSON object", raw=text)
    decoder = json.JSONDecoder()
    for body in (t[start:], re.sub(r",\s*([}\]])", r"\1", t[start:])):
        try:
            return decoder.raw_decode(body)[0]
        except json.JSONDecodeError as e:
            error = e
    if error.pos >= len(body) - 1:
        raise LLMOutputError("the model's JSON is cut off (raise max_tokens?)", raw=text)
    raise LLMOutputError(f"the model's reply is not valid JSON ({error.msg} at column {error.colno})", raw=text)


def repair_draft(data: Any, *, request: str, inputs: PlanInputs) -> Repair:
    """Unambiguous fixes to a draft-shaped dict; each one is noted."""
    notes: list[str] = []
    if not isinstance(data, dict):
        raise LLMOutputError(f"expected a JSON object, got {type(data).__name__}")
    d = dict(data)
    allowed = set(PlanDraft.model_fields)
    for k in list(d):
        if k not in allowed:
            notes.append(f"dropped unknown field {k!r}")
            d.pop(k)
    if not isinstance(d.get("prompt"), str) or not d.get("prompt", "").strip():
        d["prompt"] = make_prompt(request) or "a person moves"
        notes.append("the prompt was missing: made it from the request")
    length = _number(d.get("length", MAX_FRAMES))
    if length is None:
        length = MAX_FRAMES
        notes.append("length was not a number: used 196")
    if not 2 <= length <= MAX_FRAMES:
        notes.append(f"length {length} clamped to 2–{MAX_FRAMES}")
        length = min(max(length, 2), MAX_FRAMES)
    d["length"] = int(length)
    tr = d.get("trajectory")
    if isinstance(tr, list):
        tr = {"segments": tr}
    if isinstance(tr, dict):
        tr = dict(tr)
        tr["kind"] = "segments"
        segs = []
        for i, seg in enumerate(tr.get("segments") or []):
            if not isinstance(seg, dict):
                notes.append(f"dropped segment {i + 1}: not an object")
                continue
            seg = {k: v for k, v in seg.items() if v is not None}
            t = str(seg.get("type", "")).strip().lower()
            t = _TYPE_ALIASES.get(t, t)
            if t != seg.get("type"):
                notes.append(f"segment {i + 1}: type {seg.get('type')!r} read as {t!r}")
            seg["type"] = t
            for k, v in list(seg.items()):
                if k not in ("type", "direction", "points"):
                    num = _number(v)
                    if num is None:
                        notes.append(f"segment {i + 1}: dropped {k}={v!r} (not a number)")
                        seg.pop(k)
                    else:
                        seg[k] = num
            segs.append(seg)
        tr["segments"] = segs
        for k in ("speed", "height"):
            if tr.get(k) is not None:
                tr[k] = _number(tr[k])
        if not segs:
            notes.append("the trajectory had no usable segments: left the path uncontrolled")
            tr = None
    elif tr is not None:
        notes.append("the trajectory was not an object: left the path uncontrolled")
        tr = None
    d["trajectory"] = tr
    known = {k.source for k in inputs.keyframes}
    library = set(names()) | set(ALIASES)
    kfs = []
    for i, kf in enumerate(d.get("keyframes") or []):
        if not isinstance(kf, dict) or not isinstance(kf.get("source"), str):
            notes.append(f"dropped keyframe {i + 1}: no source")
            continue
        src = kf["source"].strip()
        if not (src in known or (src.startswith("pose:") and src[5:].lower() in library)):
            notes.append(f"dropped keyframe {i + 1}: {src!r} is neither a keyframe the user gave nor a library pose")
            continue
        frame = _number(kf.get("frame")) if kf.get("frame") is not None else None
        if frame is not None:
            frame = round(frame)
            if not 0 <= frame < d["length"]:
                notes.append(f"keyframe {src}: frame {frame} clamped into the motion")
                frame = min(max(frame, 0), d["length"] - 1)
        kfs.append({"source": src, "frame": frame, **({"description": kf["description"]} if isinstance(kf.get("description"), str) else {})})
    d["keyframes"] = kfs
    qs = d.get("questions") or []
    d["questions"] = [q for q in qs if isinstance(q, str) and q.strip()][:3] if isinstance(qs, list) else []
    return Repair(d, notes)


def _number(v: Any) -> float | None:
    if isinstance(v, bool):
        return None
    if isinstance(v, int | float):
        return float(v)
    if isinstance(v, str):
        m = re.fullmatch(r"\s*(-?\d+(?:\.\d+)?)\s*[a-z/°]*\s*", v.lower())
        return float(m.group(1)) if m else None
    return None


class OpenAIPlanner:
    """Plans through an OpenAI-compatible endpoint (OpenAI, vLLM, llama.cpp's server, ...)."""

    def __init__(self, config: LLMConfig | None = None) -> None:
        try:
            import openai
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise MissingResourceError("LLM planning needs the openai client: pip install 'ikmo[llm]'") from e
        self.config = (config or LLMConfig()).resolved()
        self._openai = openai
        self.client = openai.OpenAI(base_url=self.config.base_url, api_key=self.config.api_key, timeout=self.config.timeout, max_retries=1)
        self._structured: Structured = self.config.structured
        if not self.config.model:
            models = self.client.models.list().data
            if not models:
                raise MissingResourceError(f"{self.config.base_url} lists no models; pass --llm-model")
            self.config.model = models[0].id

    @property
    def name(self) -> str:
        return f"llm:{self.config.model}"

    def _complete(self, messages: list[dict[str, str]]) -> str:
        schema = llm_schema()
        formats: list[tuple[Structured, dict[str, Any] | None]] = []
        if self._structured in ("auto", "json_schema"):
            formats.append(("json_schema", {"type": "json_schema", "json_schema": {"name": "plan_draft", "schema": schema, "strict": True}}))
        if self._structured in ("auto", "json_object"):
            formats.append(("json_object", {"type": "json_object", "schema": schema}))
        if self._structured == "none" or not formats:
            formats.append(("none", None))
        last_error: Exception | None = None
        for kind, fmt in formats:
            kwargs: dict[str, Any] = {"model": self.config.model, "messages": messages, "temperature": self.config.temperature,
                                      "max_tokens": self.config.max_tokens}  # fmt: skip
            if fmt is not None:
                kwargs["response_format"] = fmt
            try:
                resp = self.client.chat.completions.create(**kwargs)
            except self._openai.APIStatusError as e:
                # Servers that do not know a response_format answer 400/422 (llama.cpp's says 500): try the next.
                if fmt is not None and (e.status_code in (400, 422) or "response_format" in str(e)):
                    last_error = e
                    continue
                raise LLMOutputError(f"{self.config.base_url} answered {e.status_code}: {str(e)[:300]}") from None
            except self._openai.APIConnectionError as e:
                raise MissingResourceError(f"cannot reach the LLM endpoint {self.config.base_url} ({e})") from None
            self._structured = kind  # remember what works
            return resp.choices[0].message.content or ""
        raise LLMOutputError(f"the endpoint refused every request format ({last_error})")

    def draft(self, conversation: list[dict[str, str]], inputs: PlanInputs, *, request: str) -> tuple[PlanDraft, list[str], str]:
        """One validated draft for the conversation so far: (draft, repair notes, raw reply)."""
        messages = [{"role": "system", "content": system_prompt(inputs)}, *conversation]
        raw = self._complete(messages)
        rep = repair_draft(extract_json(raw), request=request, inputs=inputs)
        try:
            return PlanDraft.model_validate(rep.data), rep.notes, raw
        except ValidationError as e:
            raise LLMOutputError(f"the model's plan is not a valid draft:\n{format_validation_error(e)}", raw=raw) from None

    def plan(
        self, conversation: list[dict[str, str]], inputs: PlanInputs | None = None, *, request: str, ask: bool = True
    ) -> tuple[MotionSpec | None, PlanDraft]:
        """Draft, repair, compose and validate; re-ask with the reason on failure; reject after that.

        With ``ask`` a draft that still has questions is returned without a spec (the dialogue
        asks them); without it the questions become notes and the plan goes ahead."""
        inputs = inputs or PlanInputs()
        convo = list(conversation)
        reason = ""
        raw = ""
        for attempt in range(1 + self.config.repair_rounds):
            try:
                draft, notes, raw = self.draft(convo, inputs, request=request)
                if draft.questions and ask:
                    return None, draft
                draft.notes += [f"the model wanted to ask: {q}" for q in draft.questions]
                draft.notes = [*draft.notes, *(f"repaired LLM output: {n}" for n in notes)]
                if attempt:
                    draft.notes.append(f"the first answer was invalid ({reason.splitlines()[0]}); the model corrected it")
                return compose_spec(draft, inputs, request=request, planner=self.name), draft
            except (LLMOutputError, SpecError) as e:
                reason = str(e)
                raw = getattr(e, "raw", raw) or raw
                convo = [*convo, {"role": "assistant", "content": raw or "{}"},
                         {"role": "user", "content": f"That plan is invalid: {reason}\nReply with the corrected JSON object only."}]  # fmt: skip
        raise LLMOutputError(f"rejected the model's plan after {1 + self.config.repair_rounds} tries: {reason}", raw=raw)
