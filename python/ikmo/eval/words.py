"""Word vectors for the evaluator's text encoder: the original GloVe files, or our stand-in.

The text-to-motion evaluator (Guo et al. 2022) reads a caption as HumanML3D ``word/POS``
tokens: ``sos`` + at most 20 tokens + ``eos``, padded with ``unk`` to 22; each token becomes
a word vector plus a one-hot over 15 POS classes, where five "VIP" word lists (locations,
body parts, objects, actions, descriptions) override the tagger's POS. Words missing from
the vocabulary become ``unk`` tagged ``OTHER``.

* :class:`GloveVectors` reads the original ``our_vab_data.npy`` / ``our_vab_words.pkl`` /
  ``our_vab_idx.pkl``. The pickles are untrusted: they are read by an unpickler that refuses
  every global, so only plain lists, dicts, strings and numbers load (a ``words.txt`` with one
  word per line may replace ``our_vab_words.pkl``).
* :class:`SentenceWordVectors` is our stand-in when those files are absent: each word is
  embedded by ikmo's own text encoder (all-MiniLM-L6-v2, offline), so no file is needed.
"""

from __future__ import annotations

import io
import pickle
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from ikmo.errors import DataError, MissingResourceError, ShapeError

#: The evaluator's POS classes, in the order of its one-hot vectors.
POS_TAGS: tuple[str, ...] = (
    "VERB", "NOUN", "DET", "ADP", "NUM", "AUX", "PRON", "ADJ", "ADV",
    "Loc_VIP", "Body_VIP", "Obj_VIP", "Act_VIP", "Desc_VIP", "OTHER",
)
POS_INDEX = {tag: i for i, tag in enumerate(POS_TAGS)}

#: Words whose POS the evaluator replaces by a "VIP" class (HumanML3D's word lists).
VIP_WORDS: dict[str, tuple[str, ...]] = {
    "Loc_VIP": ("left", "right", "clockwise", "counterclockwise", "anticlockwise", "forward", "back", "backward",
                "up", "down", "straight", "curve"),
    "Body_VIP": ("arm", "chin", "foot", "feet", "face", "hand", "mouth", "leg", "waist", "eye", "knee", "shoulder",
                 "thigh"),
    "Obj_VIP": ("stair", "dumbbell", "chair", "window", "floor", "car", "ball", "handrail", "baseball", "basketball"),
    "Act_VIP": ("walk", "run", "swing", "pick", "bring", "kick", "put", "squat", "throw", "hop", "dance", "jump",
                "turn", "stumble", "stop", "sit", "lift", "lower", "raise", "wash", "stand", "kneel", "stroll",
                "rub", "bend", "balance", "flap", "jog", "shuffle", "lean", "rotate", "spin", "spread", "climb"),
    "Desc_VIP": ("slowly", "carefully", "fast", "careful", "slow", "quickly", "happy", "angry", "sad", "happily",
                 "angrily", "sadly"),
}
_VIP_OF = {w: tag for tag, words in VIP_WORDS.items() for w in words}

MAX_TEXT_LEN = 20  # tokens kept before sos/eos are added
GLOVE_PREFIX = "our_vab"


class WordVectors(Protocol):
    """Vectors for words; ``None`` for a word outside the vocabulary."""

    name: str
    dim: int

    def lookup(self, words: Sequence[str]) -> list[np.ndarray | None]: ...


def pad_tokens(tokens: Sequence[str], max_len: int = MAX_TEXT_LEN) -> tuple[list[str], int]:
    """``sos`` + tokens (cropped to ``max_len``) + ``eos``, padded with ``unk`` to ``max_len + 2``;
    returns the padded list and the sentence length (sos and eos included)."""
    kept = [t for t in tokens if t][:max_len]
    sent = ["sos/OTHER", *kept, "eos/OTHER"]
    return sent + ["unk/OTHER"] * (max_len + 2 - len(sent)), len(sent)


def _split_token(token: str) -> tuple[str, str]:
    word, sep, pos = token.rpartition("/")
    if not sep:  # a bare word
        return token, "OTHER"
    return word, pos


def encode_tokens(
    batch: Sequence[Sequence[str]], words: WordVectors, max_len: int = MAX_TEXT_LEN
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Token lists → ``word_embs [B, L, dim]``, ``pos_onehot [B, L, 15]``, ``lengths [B]``
    (``L = max_len + 2``), exactly as the evaluator's word vectorizer builds them."""
    padded = [pad_tokens(tokens, max_len) for tokens in batch]
    vocab = sorted({_split_token(t)[0] for toks, _ in padded for t in toks} | {"unk"})
    table = dict(zip(vocab, words.lookup(vocab), strict=True))
    unk = table["unk"]
    if unk is None:
        raise DataError(f"word vectors {words.name!r}: the vocabulary has no 'unk' entry")
    b, length = len(batch), max_len + 2
    embs = np.zeros((b, length, words.dim), dtype=np.float32)
    pos = np.zeros((b, length, len(POS_TAGS)), dtype=np.float32)
    lengths = np.zeros(b, dtype=np.int64)
    for i, (toks, n) in enumerate(padded):
        lengths[i] = n
        for j, token in enumerate(toks):
            word, tag = _split_token(token)
            vec = table[word]
            if vec is None:
                embs[i, j] = unk
                pos[i, j, POS_INDEX["OTHER"]] = 1
                continue
            embs[i, j] = vec
            tag = _VIP_OF.get(word, tag)
            pos[i, j, POS_INDEX.get(tag, POS_INDEX["OTHER"])] = 1
    return embs, pos, lengths


# --- the original GloVe files ------------------------------------------------------------------


class _PlainUnpickler(pickle.Unpickler):
    """Loads only what needs no global: lists, dicts, tuples, strings, numbers."""

    def __init__(self, data: bytes, source: Path) -> None:
        super().__init__(io.BytesIO(data))
        self.source = source

    def find_class(self, module: str, name: str):  # type: ignore[override]
        raise DataError(
            f"{self.source}: refusing to unpickle {module}.{name} (only plain lists, dicts, strings and numbers are "
            "loaded from untrusted pickles); convert it in a trusted session, e.g. write the words one per line "
            f"to {self.source.with_name('words.txt')}"
        )


def read_plain_pickle(path: Path) -> object:
    """A pickle holding only builtin containers and scalars (never runs code)."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise MissingResourceError(f"{path}: cannot read ({e.strerror or e})") from None
    try:
        return _PlainUnpickler(data, path).load()
    except DataError:
        raise
    except Exception as e:  # a truncated or foreign file: pickle raises many types
        raise DataError(f"{path}: not a readable pickle ({type(e).__name__}: {e})") from None


class GloveVectors:
    """The evaluator's GloVe vocabulary: ``<prefix>_data.npy`` (``[N, 300]``), the word list
    ``<prefix>_words.pkl`` (or ``words.txt``) and ``<prefix>_idx.pkl`` (word → row)."""

    name = "glove"

    def __init__(self, vectors: np.ndarray, word_to_row: dict[str, int], source: str) -> None:
        self.vectors = vectors
        self.word_to_row = word_to_row
        self.dim = int(vectors.shape[1])
        self.source = source

    @classmethod
    def load(cls, folder: str | Path, prefix: str = GLOVE_PREFIX) -> GloveVectors:
        root = Path(folder)
        data_path = root / f"{prefix}_data.npy"
        words_pkl, words_txt = root / f"{prefix}_words.pkl", root / "words.txt"
        idx_path = root / f"{prefix}_idx.pkl"
        if not root.is_dir():
            raise MissingResourceError(
                f"GloVe folder {root} not found: expected {data_path.name}, {words_pkl.name} and {idx_path.name} "
                "(the text-to-motion evaluator's word vectors, 'glove/' in its release)"
            )
        if not data_path.is_file():
            raise MissingResourceError(f"{data_path}: missing; expected the GloVe vectors, a float array [N, 300]")
        try:
            vectors = np.load(data_path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise DataError(f"{data_path}: not a readable .npy array ({e})") from None
        if vectors.ndim != 2 or not np.issubdtype(vectors.dtype, np.floating):
            raise DataError(f"{data_path}: expected a float array [N, dim], got shape {vectors.shape} ({vectors.dtype})")
        if words_txt.is_file():
            words: object = words_txt.read_text(encoding="utf-8").splitlines()
        elif words_pkl.is_file():
            words = read_plain_pickle(words_pkl)
        else:
            raise MissingResourceError(f"{words_pkl}: missing; expected the GloVe word list (or {words_txt}, one word a line)")
        if not isinstance(words, list) or not all(isinstance(w, str) for w in words):
            raise DataError(f"{words_pkl}: expected a list of words (strings)")
        if idx_path.is_file():
            idx = read_plain_pickle(idx_path)
            if not isinstance(idx, dict) or not all(isinstance(k, str) and isinstance(v, int) for k, v in idx.items()):
                raise DataError(f"{idx_path}: expected a dict word → row index")
        elif words_txt.is_file():
            idx = {w: i for i, w in enumerate(words)}
        else:
            raise MissingResourceError(f"{idx_path}: missing; expected the GloVe word → row index (a pickled dict)")
        rows = {w: idx[w] for w in words if w in idx}
        bad = [w for w, r in rows.items() if not 0 <= r < len(vectors)]
        if bad:
            raise DataError(f"{idx_path}: row {rows[bad[0]]} of {bad[0]!r} is outside {data_path.name} ({len(vectors)} rows)")
        if "unk" not in rows:
            raise DataError(f"{root}: the GloVe vocabulary has no 'unk' word, which the evaluator pads with")
        return cls(vectors.astype(np.float32), rows, str(root))

    def lookup(self, words: Sequence[str]) -> list[np.ndarray | None]:
        return [self.vectors[self.word_to_row[w]] if w in self.word_to_row else None for w in words]


# --- our stand-in ----------------------------------------------------------------------------


class SentenceWordVectors:
    """Each word embedded on its own by a sentence encoder (ikmo's offline MiniLM by default):
    a vocabulary without files, covering every word."""

    def __init__(self, encoder_name: str = "minilm") -> None:
        from ikmo.text import load_text_encoder

        self._encoder = load_text_encoder(encoder_name)
        self.name = encoder_name
        self.dim = int(self._encoder.dim)
        self._cache: dict[str, np.ndarray] = {}

    def lookup(self, words: Sequence[str]) -> list[np.ndarray | None]:
        missing = [w for w in dict.fromkeys(words) if w not in self._cache]
        if missing:
            emb = self._encoder.encode(missing).numpy().astype(np.float32)
            if emb.shape != (len(missing), self.dim):
                raise ShapeError(f"text encoder {self.name!r}: expected [{len(missing)}, {self.dim}], got {emb.shape}")
            self._cache.update(zip(missing, emb, strict=True))
        return [self._cache[w] for w in words]


def load_word_vectors(source: str, glove_dir: str | Path | None = None) -> WordVectors:
    """``"glove"`` (needs ``glove_dir``) or the name of an ikmo text encoder (``"minilm"``)."""
    if source == "glove":
        if glove_dir is None:
            raise MissingResourceError(
                f"this evaluator reads GloVe word vectors: pass --glove DIR (the folder with {GLOVE_PREFIX}_data.npy, "
                f"{GLOVE_PREFIX}_words.pkl and {GLOVE_PREFIX}_idx.pkl)"
            )
        return GloveVectors.load(glove_dir)
    return SentenceWordVectors(source)
