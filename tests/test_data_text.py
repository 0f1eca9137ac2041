"""Caption lines, tokens, captions from labels and descriptions, left/right swapping."""

from __future__ import annotations

import pytest

from ikmo.data.captions import bandai_captions, description_caption
from ikmo.data.texts import (
    Caption,
    format_line,
    make_caption,
    parse_line,
    read_captions,
    swap_left_right,
    tokenize,
)
from ikmo.errors import DataError


def test_parse_humanml3d_lines():
    line = "a man kicks something or someone with his left leg.#a/DET man/NOUN kick/VERB#0.0#0.0"
    c = parse_line(line)
    assert c == Caption("a man kicks something or someone with his left leg.", ("a/DET", "man/NOUN", "kick/VERB"), 0.0, 0.0)
    assert c.whole
    sub = parse_line("turns.#turn/VERB#1.5#3.0")
    assert (sub.start, sub.end, sub.whole) == (1.5, 3.0, False)
    assert parse_line("x.#x/NOUN#nan#nan").whole  # the field reads NaN as 0
    assert parse_line(format_line(c)) == c


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("no fields at all", r"expected 'caption#tokens#start#end' \(4 fields split by '#'\), got 1"),
        ("a#b#c#d#e", "got 5 field"),
        ("#a/DET#0#0", "empty caption"),
        ("walks.#walk/VERB#one#2", "start/end must be seconds"),
        ("walks.#walk/VERB#3.0#2.0", r"end \(2 s\) must come after start \(3 s\)"),
        ("walks.#walk/VERB#-1#2.0", "finite and non-negative"),
    ],
)
def test_bad_lines_name_file_and_line(line, message):
    with pytest.raises(DataError, match=r"^t\.txt:7: .*" + message):
        parse_line(line, "t.txt", 7)


def test_read_captions(tmp_path):
    p = tmp_path / "x.txt"
    p.write_text("ok.##0.0#0.0\n\nbad line\n")
    with pytest.raises(DataError, match=r"x\.txt:3:"):
        read_captions(p)
    p.write_text("\n")
    with pytest.raises(DataError, match="no captions"):
        read_captions(p)


def test_tokens_are_lemma_pos_pairs():
    assert tokenize("A man kicks something or someone with his left leg.") == (
        "a/DET", "man/NOUN", "kick/VERB", "something/PRON", "or/CCONJ", "someone/PRON", "with/ADP",
        "his/DET", "left/ADJ", "leg/NOUN",
    )  # fmt: skip
    assert tokenize("a person turns left and runs") == ("a/DET", "person/NOUN", "turn/VERB", "left/ADV", "and/CCONJ", "run/VERB")
    assert tokenize("someone waves both hands") == ("someone/PRON", "wave/VERB", "both/DET", "hand/NOUN")
    assert make_caption("a person jumps.").tokens == ("a/DET", "person/NOUN", "jump/VERB")


def test_swap_left_right():
    assert swap_left_right("Left hand up, then the right leg; leftover") == "Right hand up, then the left leg; leftover"


def test_bandai_captions():
    caps = bandai_captions("walk-turn-left", "elderly")
    assert caps[0] == "a person walks forward and turns left like an elderly person."
    assert all("left" in c for c in caps)
    assert bandai_captions("raise-up-right-hand", "normal")[0] == "a person raises the right hand."
    with pytest.raises(ValueError, match="unknown Bandai label"):
        bandai_captions("fly", "normal")


@pytest.mark.parametrize(
    ("description", "caption"),
    [
        ("walk", "a person walks."),
        ("playground - climb, hang, swing", "a person climbs, hangs and swings on a playground."),
        ("run/jog", "a person runs or jogs."),
        ("Start Walk Stop", "a person starts to walk and then stops."),
        ("soccer - kick ball", "a person kicks ball while playing soccer."),
        ("basketball - forward dribble", "a person dribbles forward while playing basketball."),
        ("slow walk", "a person walks slowly."),
        ("salsa dance (CMU subject 60 or 61; exact trial id not stated by source)", "a person dances salsa."),
        ("wash self", "a person washes themselves."),
        ("", None),
    ],
)
def test_description_captions(description, caption):
    assert description_caption(description) == caption
