"""Captions for converted takes: from labels (Bandai content × style), from CMU's terse trial
descriptions ("playground - climb, hang, swing"), or a template when a source has neither.

Captions follow HumanML3D's register: third person, present tense, "a person ...".
"""

from __future__ import annotations

import re

TEMPLATE = "a person moves."

# --- Bandai-Namco dataset-2: content and style labels ----------------------------------------

BANDAI_CONTENT = {
    "walk": ("walks forward", "walks"),
    "walk-turn-left": ("walks forward and turns left", "walks and makes a left turn"),
    "walk-turn-right": ("walks forward and turns right", "walks and makes a right turn"),
    "run": ("runs forward", "runs"),
    "wave-both-hands": ("waves both hands", "waves with both hands"),
    "wave-left-hand": ("waves the left hand", "waves with the left hand"),
    "wave-right-hand": ("waves the right hand", "waves with the right hand"),
    "raise-up-both-hands": ("raises both hands", "lifts both hands up"),
    "raise-up-left-hand": ("raises the left hand", "lifts the left hand up"),
    "raise-up-right-hand": ("raises the right hand", "lifts the right hand up"),
}
# style: (adverbial phrase, subject noun phrase)
BANDAI_STYLE = {
    "active": ("energetically", "an energetic person"),
    "elderly": ("like an elderly person", "an elderly person"),
    "exhausted": ("wearily", "an exhausted person"),
    "feminine": ("in a feminine manner", "a person with a feminine style"),
    "masculine": ("in a masculine manner", "a person with a masculine style"),
    "normal": ("normally", "a person"),
    "youthful": ("in a youthful way", "a youthful person"),
}


def bandai_captions(content: str, style: str) -> list[str]:
    """Three phrasings of one content × style label pair."""
    try:
        verb, verb2 = BANDAI_CONTENT[content]
        adverb, subject = BANDAI_STYLE[style]
    except KeyError as e:
        raise ValueError(f"unknown Bandai label {e.args[0]!r}") from None
    if style == "normal":
        return [f"a person {verb}.", f"someone {verb2}.", f"a person {verb} normally."]
    return [f"a person {verb} {adverb}.", f"{subject} {verb2}.", f"someone {verb2} {adverb}."]


def label_caption(stem: str, content: str | None, style: str | None) -> str:
    """A caption for a take whose labels we do not know: the content label's words (or the file
    name's, without its corpus prefix and take number) and the style's, if any.

    ``("dataset-2_jump-high_proud_003", "jump-high", "proud")`` → ``"a person does jump high in a proud style."``
    """
    words = content or re.sub(r"^dataset-\d+_", "", stem)
    words = re.sub(r"[_\-]+", " ", re.sub(r"_?\d+$", "", words)).strip().lower() or "a motion"
    known_style = BANDAI_STYLE.get(style or "")
    manner = f" {known_style[0]}" if known_style else f" in a {style.replace('-', ' ')} style" if style else ""
    return f"a person does {words}{manner}."


# --- CMU trial descriptions --------------------------------------------------------------------

_THIRD_PERSON_IRREGULAR = {"go": "goes", "do": "does", "be": "is", "have": "has"}
_BASE_VERBS = {
    "walk", "run", "jog", "jump", "hop", "climb", "hang", "swing", "sit", "stand", "dangle", "descend", "rock",
    "lower", "go", "hold", "drop", "lean", "pull", "push", "bend", "scoop", "rise", "lift", "raise", "wave",
    "punch", "strike", "kick", "wash", "balance", "turn", "start", "stop", "dribble", "shoot", "dance", "spin",
    "step", "move", "throw", "catch", "reach", "crouch", "squat", "kneel", "crawl", "roll", "stretch", "fold",
    "march", "sway", "twist", "clap", "shake", "look", "bow", "pick", "carry", "grab", "touch", "fall", "lie",
    "slide", "leap", "land", "bounce", "pivot", "tiptoe", "play", "fight", "block", "dodge",
}  # fmt: skip
_CONTEXT = {
    "playground": "on a playground",
    "basketball": "while playing basketball",
    "soccer": "while playing soccer",
    "dance": "while dancing",
}
_PHRASES = {
    "indian dance": "does an indian dance",
    "salsa dance": "dances salsa",
    "martial arts": "performs martial arts moves",
    "swordplay": "fights with a sword",
    "run/jog": "runs or jogs",
    "punch/strike": "punches and strikes",
}


_MANNER = {"slow": "slowly", "brisk": "briskly", "fast": "fast", "quick": "quickly", "small": "in small steps"}


def _third_person(verb: str) -> str:
    if verb in _THIRD_PERSON_IRREGULAR:
        return _THIRD_PERSON_IRREGULAR[verb]
    if verb.endswith(("s", "sh", "ch", "x", "z", "o")):
        return verb + "es"
    if verb.endswith("y") and verb[-2:-1] not in "aeiou":
        return verb[:-1] + "ies"
    return verb + "s"


def _action(phrase: str) -> str:
    phrase = phrase.strip()
    if phrase in _PHRASES:
        return _PHRASES[phrase]
    m = re.fullmatch(r"start (\w+) stop", phrase)
    if m:
        return f"starts to {m.group(1)} and then stops"
    words = phrase.split()
    if not words:
        return ""
    if len(words) == 2 and words[1] in _BASE_VERBS:
        if words[0] in _MANNER:
            return f"{_third_person(words[1])} {_MANNER[words[0]]}"
        if words[0] in ("forward", "backward", "sideways"):
            return f"{_third_person(words[1])} {words[0]}"
    if "/" in words[0]:
        alts = [w for w in words[0].split("/") if w]
        if alts and all(a in _BASE_VERBS for a in alts):
            return " or ".join(_third_person(a) for a in alts) + (" " + " ".join(words[1:]) if words[1:] else "")
    if words[0] in _BASE_VERBS:
        rest = " ".join(words[1:]).replace("self", "themselves")
        return (_third_person(words[0]) + " " + rest).strip()
    return "does " + phrase


def _join(actions: list[str]) -> str:
    actions = [a for a in actions if a]
    # "does X, does Y" reads "does X, Y".
    actions = [a[5:] if a.startswith("does ") and i and actions[i - 1].startswith("does ") else a for i, a in enumerate(actions)]
    if len(actions) <= 1:
        return "".join(actions)
    return ", ".join(actions[:-1]) + " and " + actions[-1]


def description_caption(description: str) -> str | None:
    """A CMU-style description → a HumanML3D-style caption (``None`` if nothing is left).

    ``"playground - climb, hang, swing"`` → ``"a person climbs, hangs and swings on a playground."``
    """
    text = re.sub(r"\([^)]*\)", " ", description).strip().lower()
    text = re.sub(r"\s+", " ", text)
    if not text:
        return None
    context = ""
    if " - " in text:
        context, text = (s.strip() for s in text.split(" - ", 1))
    actions = _join([_action(p) for p in re.split(r",|;", text)])
    if not actions:
        return None
    where = _CONTEXT.get(context, f"({context})" if context else "")
    return f"a person {actions}{' ' + where if where else ''}."
