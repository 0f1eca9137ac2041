"""HumanML3D caption files: one ``caption#tokens#start#end`` line per description.

``tokens`` are ``lemma/POS`` pairs (spaCy's universal tags), which the field's evaluator
feeds to GloVe; ``start``/``end`` (seconds) select a sub-clip, ``0.0#0.0`` the whole motion.
Our converter writes tokens with :func:`tokenize`, a lexicon tagger for motion vocabulary
(spaCy's models are not installable offline); unknown words get a suffix-based guess.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

from ikmo.errors import DataError


@dataclass(frozen=True)
class Caption:
    text: str
    tokens: tuple[str, ...] = ()
    start: float = 0.0  # seconds; 0, 0 = the whole motion
    end: float = 0.0

    @property
    def whole(self) -> bool:
        return self.start == 0.0 and self.end == 0.0


def parse_line(line: str, source: str | os.PathLike[str] = "<string>", lineno: int = 1) -> Caption:
    """One ``caption#tokens#start#end`` line (NaN start/end mean 0, as in the field's loader)."""
    parts = line.rstrip("\r\n").split("#")
    where = f"{source}:{lineno}"
    if len(parts) != 4:
        raise DataError(f"{where}: expected 'caption#tokens#start#end' (4 fields split by '#'), got {len(parts)} field(s)")
    text, tokens, start_s, end_s = (p.strip() for p in parts)
    if not text:
        raise DataError(f"{where}: empty caption")
    try:
        start, end = float(start_s or 0.0), float(end_s or 0.0)
    except ValueError:
        raise DataError(f"{where}: start/end must be seconds, got '{start_s}' and '{end_s}'") from None
    start = 0.0 if math.isnan(start) else start
    end = 0.0 if math.isnan(end) else end
    if start < 0 or end < 0 or math.isinf(start) or math.isinf(end):
        raise DataError(f"{where}: start/end must be finite and non-negative, got {start:g} and {end:g}")
    if not (start == 0.0 and end == 0.0) and end <= start:
        raise DataError(f"{where}: end ({end:g} s) must come after start ({start:g} s)")
    return Caption(text=text, tokens=tuple(t for t in tokens.split(" ") if t), start=start, end=end)


def read_captions(path: str | os.PathLike[str]) -> list[Caption]:
    """All lines of a caption file; a line that does not parse raises naming file and line."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise DataError(f"{p}: not UTF-8 text") from None
    except OSError as e:
        raise DataError(f"{p}: cannot read the caption file ({e.strerror or e})") from None
    out = [parse_line(line, p, i) for i, line in enumerate(text.splitlines(), 1) if line.strip()]
    if not out:
        raise DataError(f"{p}: no captions")
    return out


def format_line(caption: Caption) -> str:
    text = caption.text.replace("#", " ").replace("\n", " ").strip()
    return f"{text}#{' '.join(caption.tokens)}#{caption.start:.1f}#{caption.end:.1f}"


# --- tokens ---------------------------------------------------------------------------------

_DET = {"a", "an", "the", "his", "her", "their", "its", "this", "that", "these", "those", "some", "each", "every",
        "another", "both", "all", "no", "any", "either"}
_PRON = {"he", "she", "they", "it", "someone", "somebody", "something", "himself", "herself", "themselves", "itself",
         "him", "them", "one", "self", "who", "what", "you", "i", "we", "me", "us"}
_ADP = {"in", "on", "at", "to", "with", "from", "into", "onto", "over", "under", "around", "across", "through",
        "of", "for", "by", "about", "like", "along", "toward", "towards", "behind", "above", "below", "near",
        "between", "after", "before", "while", "during", "without", "off", "against", "upon", "as", "than"}
_CCONJ = {"and", "or", "but", "so", "yet", "nor"}
_AUX = {"is", "are", "was", "were", "be", "been", "being", "has", "have", "had", "can",
        "could", "will", "would", "should", "may", "might", "must"}
_NUM = {"one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "twice", "once"}
_ADV = {"forward", "forwards", "backward", "backwards", "back", "up", "down", "away", "around", "again", "slowly",
        "quickly", "fast", "then", "very", "together", "normally", "sideways", "high", "low", "out", "still",
        "energetically", "wearily", "actively", "briskly", "gently", "lightly", "heavily", "proudly", "way",
        "there", "here", "also", "repeatedly", "counterclockwise", "clockwise", "straight", "ahead",
        "off", "over", "too", "just", "only", "almost", "while"}
_ADJ = {"left", "right", "both", "elderly", "old", "young", "youthful", "exhausted", "tired", "active",
        "energetic", "feminine", "masculine", "normal", "small", "big", "large", "long", "short", "uneven",
        "expressive", "high", "low", "slow", "quick", "brisk", "other", "first", "second", "next", "last",
        "lively", "indian", "martial", "sideways", "crossover", "free", "graceful", "raised"}
# Verbs in base form, with irregular inflections mapped to them.
_VERBS = {"walk", "run", "jog", "jump", "hop", "skip", "climb", "hang", "swing", "sit", "stand", "dangle",
          "descend", "rock", "lower", "go", "hold", "drop", "lean", "pull", "push", "bend", "scoop", "rise",
          "lift", "raise", "wave", "punch", "strike", "kick", "wash", "balance", "turn", "start", "stop",
          "dribble", "shoot", "dance", "spin", "step", "move", "perform", "do", "make", "play", "throw", "catch",
          "reach", "crouch", "squat", "kneel", "crawl", "roll", "stretch", "fold", "shuffle", "march", "sway",
          "swap", "twist", "rotate", "clap", "shake", "nod", "look", "bow", "pick", "put", "place", "carry",
          "grab", "touch", "fall", "get", "lie", "slide", "stumble", "limp", "pace", "wander", "stride",
          "point", "gesture", "flail", "swim", "fight", "block", "dodge", "duck", "lunge", "land", "leap",
          "bounce", "hit", "tap", "cross", "circle", "pivot", "arch", "tilt", "wobble", "tiptoe", "hike",
          "traverse", "shift", "swagger", "saunter", "trudge", "stroll"}
_IRREGULAR = {"ran": "run", "running": "run", "runs": "run", "goes": "go", "went": "go", "going": "go",
              "sat": "sit", "sitting": "sit", "stood": "stand", "held": "hold", "rose": "rise", "risen": "rise",
              "struck": "strike", "swung": "swing", "hung": "hang", "fell": "fall", "fallen": "fall",
              "got": "get", "lay": "lie", "lying": "lie", "lies": "lie", "does": "do", "did": "do", "done": "do",
              "made": "make", "threw": "throw", "thrown": "throw", "caught": "catch", "put": "put",
              "hit": "hit", "shot": "shoot", "stepping": "step", "stepped": "step", "hopping": "hop",
              "hopped": "hop", "skipping": "skip", "jogging": "jog", "jogged": "jog", "swimming": "swim",
              "dropping": "drop", "dropped": "drop", "spinning": "spin", "leapt": "leap", "fought": "fight",
              "shook": "shake", "stopped": "stop", "stopping": "stop", "dribbling": "dribble",
              "dancing": "dance", "dances": "dance", "danced": "dance", "waving": "wave", "raising": "raise"}
_NOUN_LEMMA = {"feet": "foot", "hands": "hand", "arms": "arm", "legs": "leg", "steps": "step", "jumps": "jump",
               "people": "person", "men": "man", "women": "woman", "jetes": "jete", "turns": "turn",
               "pirouettes": "pirouette", "knees": "knee", "shoulders": "shoulder", "fingers": "finger",
               "toes": "toe", "hips": "hip", "circles": "circle", "times": "time", "kicks": "kick",
               "punches": "punch", "moves": "move", "stairs": "stair"}
_NOUNS = {"person", "man", "woman", "hand", "arm", "leg", "foot", "head", "body", "knee", "shoulder", "hip",
          "finger", "toe", "ground", "floor", "ball", "playground", "terrain", "dance", "swordplay", "basketball",
          "soccer", "salsa", "arts", "motion", "movement", "step", "jump", "turn", "kick", "punch", "time",
          "circle", "pirouette", "jete", "arabesque", "attitude", "dribble", "way", "manner", "place", "air",
          "side", "direction", "position", "pose", "stair", "chair", "wall", "door", "line", "path", "recording",
          "capture", "clip", "walk", "run", "move", "rond", "jambe", "glissade", "cartwheel", "coupe", "tendue",
          "pointe", "terre", "axis", "upper", "torso", "waist", "chest", "style", "partner", "mood"}


def _lemma_pos(word: str, prev: tuple[str | None, str | None], next_word: str | None) -> tuple[str, str]:
    """Lemma and POS of ``word`` given the two previous tags and the next word."""
    prev_pos, prev2_pos = prev
    if word.isdigit():
        return word, "NUM"
    if word == "to" and next_word in _VERBS:
        return word, "PART"
    if word in ("left", "right"):
        # "his left leg" (ADJ) vs "turns left" (ADV).
        return word, "ADJ" if next_word in _NOUNS or next_word in _NOUN_LEMMA else "ADV"
    for table, tag in ((_DET, "DET"), (_CCONJ, "CCONJ"), (_AUX, "AUX"), (_PRON, "PRON")):
        if word in table:
            return word, tag
    verb = _IRREGULAR.get(word) or _verb_base(word)
    noun = _NOUN_LEMMA.get(word) or (word if word in _NOUNS else None)
    if noun is None and word.endswith("s") and word[:-1] in _NOUNS:
        noun = word[:-1]
    if verb and noun:
        # "a kick" / "does forward jumps" are nouns; "a person kicks" / "and turns" are verbs.
        nominal = prev_pos in ("DET", "ADJ", "NUM", "ADP") or (prev_pos == "ADV" and prev2_pos in ("VERB", "AUX"))
        return (noun, "NOUN") if nominal else (verb, "VERB")
    if verb:
        return verb, "VERB"
    if noun:
        return noun, "NOUN"
    for table, tag in ((_NUM, "NUM"), (_ADP, "ADP"), (_ADV, "ADV"), (_ADJ, "ADJ")):
        if word in table:
            return word, tag
    if word.endswith("ly") and len(word) > 4:
        return word, "ADV"
    return word, "NOUN"


def _verb_base(word: str) -> str | None:
    if word in _VERBS:
        return word
    candidates = []
    if word.endswith("ies"):
        candidates.append(word[:-3] + "y")
    if word.endswith("es"):
        candidates.append(word[:-2])
    if word.endswith("s"):
        candidates.append(word[:-1])
    if word.endswith("ing"):
        stem = word[:-3]
        candidates += [stem, stem + "e", stem[:-1] if len(stem) > 2 and stem[-1] == stem[-2] else stem]
    if word.endswith("ed"):
        stem = word[:-2]
        candidates += [stem, stem + "e", word[:-1], stem[:-1] if len(stem) > 2 and stem[-1] == stem[-2] else stem]
    return next((c for c in candidates if c in _VERBS), None)


def tokenize(caption: str) -> tuple[str, ...]:
    """``"A person walks forward."`` → ``("a/DET", "person/NOUN", "walk/VERB", "forward/ADV")``."""
    words = re.findall(r"[a-z0-9]+(?:'[a-z]+)?", caption.lower())
    out: list[str] = []
    tags: list[str | None] = [None, None]
    for i, word in enumerate(words):
        lemma, pos = _lemma_pos(word, (tags[-1], tags[-2]), words[i + 1] if i + 1 < len(words) else None)
        out.append(f"{lemma}/{pos}")
        tags.append(pos)
    return tuple(out)


def make_caption(text: str) -> Caption:
    return Caption(text=text.strip(), tokens=tokenize(text))


_LR = re.compile(r"\b(left|right|Left|Right|LEFT|RIGHT)\b")


def swap_left_right(text: str) -> str:
    """The caption of a mirrored motion (HumanML3D's "M" copies swap the words the same way)."""
    table = {"left": "right", "right": "left", "Left": "Right", "Right": "Left", "LEFT": "RIGHT", "RIGHT": "LEFT"}
    return _LR.sub(lambda m: table[m.group(0)], text)
