"""Interaction Agent: a multi-turn conversation that ends in a MotionSpec.

Each user message goes to the planner (rule-based offline, or an LLM); when something is
missing — no path and no "in place", or nothing to do at all — the agent asks back instead of
guessing. Otherwise it answers with a summary of the plan and waits for "ok" (or changes).

With the rule-based backend, later messages *replace* what they mention (a new path, speed or
length) and *add* timed actions and keyframe images (``photo.jpg@40`` anywhere in a message);
with an LLM backend the whole conversation is the model's context.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from ikmo.agents import trajectory as traj_mod
from ikmo.agents.keyframes import IMAGE_SUFFIXES, KeyframeRequest, parse_keyframe_arg
from ikmo.agents.planner import (
    PlanDraft,
    PlanInputs,
    compose_spec,
    make_prompt,
    parse_request,
    rule_based_draft,
)
from ikmo.errors import SpecError
from ikmo.spec import MotionSpec

_CONFIRM = re.compile(r"^\s*(ok|okay|yes|y|done|good|great|looks good|go|save|that's it|perfect|fine)\W*\s*$", re.I)
_SOURCE = re.compile(r"(\S+?(?:" + "|".join(re.escape(s) for s in sorted(IMAGE_SUFFIXES | {".npy", ".npz", ".json"})) + r")(?:@\d+(?:\.\d+)?s?)?|pose:[a-z-]+(?:@\d+(?:\.\d+)?s?)?)", re.I)


@dataclass
class Turn:
    """The agent's answer to one message."""

    reply: str
    spec: MotionSpec | None = None
    questions: list[str] = field(default_factory=list)
    done: bool = False


@dataclass
class _State:
    """What the rule-based agent has gathered so far."""

    prompt_text: str = ""
    path_text: str | None = None
    in_place: bool = False
    speed: float | None = None
    length: int | None = None
    actions: list[str] = field(default_factory=list)


class Dialogue:
    """Talk a request into a MotionSpec. ``backend`` is ``"rule"`` or an :class:`~ikmo.agents.llm.OpenAIPlanner`."""

    def __init__(self, backend: object = "rule", inputs: PlanInputs | None = None, *, trajectory: str | None = None,
                 length: int | None = None, speed: float | None = None) -> None:  # fmt: skip
        self.backend = backend
        self.inputs = inputs or PlanInputs()
        self.trajectory = trajectory
        self.length = length
        self.speed = speed
        self.history: list[dict[str, str]] = []
        self.spec: MotionSpec | None = None
        self._state = _State()

    def send(self, message: str) -> Turn:
        """One user message in, the agent's answer out."""
        if _CONFIRM.match(message) and self.spec is not None:
            self._log(message, "Saved the plan.")
            return Turn("Saved the plan.", spec=self.spec, done=True)
        message = self._take_sources(message)
        try:
            if self.backend == "rule":
                draft = self._rule_draft(message)
                if draft.questions:
                    return self._ask(message, draft.questions)
                spec = compose_spec(draft, self.inputs, request=self._request(), planner="rule-based")
            else:
                convo = [*self.history, {"role": "user", "content": message}]
                spec, draft = self.backend.plan(convo, self.inputs, request=self._request(message), ask=True)  # type: ignore[attr-defined]
                if spec is None:
                    return self._ask(message, draft.questions)
        except SpecError as e:
            reply = f"I could not make that into a motion: {e}\nWhat should I change?"
            self._log(message, reply)
            return Turn(reply, questions=[str(e)])
        self.spec = spec
        reply = summarize(spec) + "\nSay 'ok' to keep this plan, or tell me what to change."
        self._log(message, reply)
        return Turn(reply, spec=spec)

    # --- helpers -----------------------------------------------------------------------------

    def _log(self, user: str, assistant: str) -> None:
        self.history += [{"role": "user", "content": user}, {"role": "assistant", "content": assistant}]

    def _ask(self, message: str, questions: list[str]) -> Turn:
        reply = "\n".join(questions)
        self._log(message, reply)
        return Turn(reply, questions=list(questions))

    def _request(self, extra: str = "") -> str:
        users = [m["content"] for m in self.history if m["role"] == "user"] + ([extra] if extra else [])
        return " / ".join(u for u in users if u.strip())

    def _take_sources(self, message: str) -> str:
        """Keyframe sources named in a message become keyframes; the rest of the text stays."""
        known = {k.source for k in self.inputs.keyframes}
        for m in _SOURCE.finditer(message):
            req: KeyframeRequest = parse_keyframe_arg(m.group(1))
            if req.source not in known:
                self.inputs.keyframes.append(req)
                known.add(req.source)
        return _SOURCE.sub("", message).strip() or message

    def _rule_draft(self, message: str) -> PlanDraft:
        s = self._state
        parsed = parse_request(message)
        has_verb = bool(parsed.prompt) and bool(re.search(r"[a-z]", message))
        if parsed.has_path:
            s.path_text = message
            s.in_place = False
        if parsed.in_place:
            s.in_place = True
            s.path_text = None
        if parsed.speed is not None:
            s.speed = parsed.speed
        if parsed.length is not None:
            s.length = parsed.length
        if parsed.events:
            s.actions.append(message)
        if not s.prompt_text or (parsed.has_path and has_verb):
            s.prompt_text = message
        text = s.path_text or ""
        if s.in_place:
            text = "stay in place"
        draft = rule_based_draft(
            text, keyframes=self.inputs.keyframes, trajectory=self.trajectory, length=self.length or s.length,
            speed=self.speed or s.speed, ask=not (s.in_place or s.path_text or self.trajectory),
        )  # fmt: skip
        if not s.prompt_text.strip() and not self.inputs.keyframes:
            draft.questions = ["What should the person do? Describe the motion, e.g. 'walk in a circle, then wave'."]
        extra = []
        for act in s.actions:
            extra += [k for k in rule_based_draft(act).keyframes if k.source.startswith("pose:")]
        draft.keyframes = [k for k in draft.keyframes if not k.source.startswith("pose:")] + extra
        prompt = make_prompt(s.prompt_text) or draft.prompt
        actions = [make_prompt(a) for a in s.actions if a != s.prompt_text]
        for a in actions:
            prompt += ", " + a.removeprefix("a person ")
        draft.prompt = prompt
        return draft


def summarize(spec: MotionSpec) -> str:
    """A few lines a person can check: prompt, length, path, keyframes, warnings."""
    lines = [f"Prompt: {spec.prompt}", f"Length: {spec.length} frames ({spec.length / spec.fps:.1f} s)"]
    tr = spec.trajectory
    if tr is None:
        lines.append("Path: not controlled")
    elif tr.kind == "segments":
        parts = []
        for seg in tr.segments:
            if isinstance(seg, traj_mod.Hold):
                parts.append("stand" + (f" {seg.duration:g} s" if seg.duration else ""))
            elif isinstance(seg, traj_mod.Circle):
                parts.append(f"circle r={seg.radius:g} m {seg.direction}")
            elif isinstance(seg, traj_mod.Line):
                parts.append(f"line {seg.length_m:g} m")
            elif isinstance(seg, traj_mod.Arc):
                parts.append(f"arc {seg.angle:g}° r={seg.radius:g} m {seg.direction}")
            elif isinstance(seg, traj_mod.SCurve):
                parts.append(f"S-curve {seg.length_m:g} m")
            else:
                parts.append(f"polyline through {len(seg.points)} points")
        lines.append("Path: " + ", then ".join(parts))
    else:
        lines.append("Path: dense points")
    for kf in spec.keyframes:
        lines.append(f"Keyframe at frame {kf.frame}: {kf.description or ''} ({kf.source})")
    lines += [f"Note: {w}" for w in spec.warnings()]
    return "\n".join(lines)
