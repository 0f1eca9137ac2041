"""The evaluator: networks, the original T2M checkpoint and GloVe loaders (on files built here in
the original formats), our checkpoints, and the errors for files that do not fit."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from ikmo.errors import CheckpointError, DataError, MissingResourceError
from ikmo.eval.evaluator import (
    PRESETS,
    Evaluator,
    EvaluatorConfig,
    dataset_fingerprint,
    find_evaluator,
    load_evaluator,
    load_t2m,
)
from ikmo.eval.words import POS_INDEX, GloveVectors, encode_tokens, pad_tokens
from tests.model_fixtures import make_dataset

SMALL = EvaluatorConfig(word_source="glove", dim_word=300, text_hidden=8, coemb=6, motion_hidden=10, movement_hidden=16,
                        movement_latent=12)
WORDS = ["unk", "sos", "eos", "person", "walk", "forward", "the", "left", "hand"]


class DictWords:
    name = "dict"

    def __init__(self, table: dict[str, np.ndarray]) -> None:
        self.table = table
        self.dim = len(next(iter(table.values())))

    def lookup(self, words):
        return [self.table.get(w) for w in words]


def test_tokens_are_padded_cropped_and_tagged_like_the_original() -> None:
    padded, n = pad_tokens([f"w{i}/NOUN" for i in range(25)])
    assert n == 22 and len(padded) == 22 and padded[0] == "sos/OTHER" and padded[-1] == "eos/OTHER"
    padded, n = pad_tokens(["walk/VERB"])
    assert n == 3 and padded[3:] == ["unk/OTHER"] * 19
    rng = np.random.default_rng(0)
    words = DictWords({w: rng.normal(size=4).astype(np.float32) for w in ("unk", "sos", "eos", "walk", "person", "left")})
    embs, pos, lens = encode_tokens([["a/DET", "person/NOUN", "walk/VERB", "left/ADV"]], words)
    assert lens.tolist() == [6] and embs.shape == (1, 22, 4) and pos.shape == (1, 22, 15)
    np.testing.assert_array_equal(embs[0, 1], words.table["unk"])  # "a": not in the vocabulary
    assert pos[0, 1].argmax() == POS_INDEX["OTHER"]
    assert pos[0, 2].argmax() == POS_INDEX["NOUN"]
    assert pos[0, 3].argmax() == POS_INDEX["Act_VIP"]  # the VIP lists override the tagger
    assert pos[0, 4].argmax() == POS_INDEX["Loc_VIP"]
    assert pos.sum(-1).tolist() == [[1.0] * 22]


def test_motion_embeddings_do_not_depend_on_the_batch() -> None:
    torch.manual_seed(0)
    ev = Evaluator.build(PRESETS["tiny"], np.zeros(263), np.ones(263)).eval()
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(48, 263)).astype(np.float32), rng.normal(size=(120, 263)).astype(np.float32)
    alone = ev.embed_motions([a], [48])
    together = ev.embed_motions([b, a], [120, 48])
    np.testing.assert_allclose(alone[0], together[1], atol=1e-5)


# --- the original T2M checkpoint, written here in its format --------------------------------


def _gru_ref(sd: dict[str, torch.Tensor], x: torch.Tensor, h0: torch.Tensor) -> torch.Tensor:
    """A bidirectional GRU over one sequence ``x [T, in]``, step by step from the equations."""

    def run(seq, suffix, h):
        w_ih, w_hh = sd[f"gru.weight_ih_l0{suffix}"], sd[f"gru.weight_hh_l0{suffix}"]
        b_ih, b_hh = sd[f"gru.bias_ih_l0{suffix}"], sd[f"gru.bias_hh_l0{suffix}"]
        for x_t in seq:
            gi, gh = w_ih @ x_t + b_ih, w_hh @ h + b_hh
            r = torch.sigmoid(gi[: len(h)] + gh[: len(h)])
            z = torch.sigmoid(gi[len(h) : 2 * len(h)] + gh[len(h) : 2 * len(h)])
            n = torch.tanh(gi[2 * len(h) :] + r * gh[2 * len(h) :])
            h = (1 - z) * n + z * h
        return h

    return torch.cat([run(x, "", h0[0]), run(x.flip(0), "_reverse", h0[1])])


def _head_ref(sd: dict[str, torch.Tensor], x: torch.Tensor, h0: torch.Tensor) -> torch.Tensor:
    e = F.linear(x, sd["input_emb.weight"], sd["input_emb.bias"])
    last = _gru_ref(sd, e, h0)
    y = F.linear(last, sd["output_net.0.weight"], sd["output_net.0.bias"])
    y = F.layer_norm(y, y.shape, sd["output_net.1.weight"], sd["output_net.1.bias"])
    return F.linear(F.leaky_relu(y, 0.2), sd["output_net.3.weight"], sd["output_net.3.bias"])


def _write_t2m(root: Path, seed: int = 0) -> tuple[Path, dict, np.ndarray, np.ndarray, np.ndarray]:
    torch.manual_seed(seed)
    ref = Evaluator.build(SMALL, np.zeros(263), np.ones(263))
    for m in ref.modules().values():  # non-trivial biases and initial states
        for p in m.parameters():
            p.data.add_(0.05 * torch.randn_like(p))
    states = {k: {kk: vv.clone() for kk, vv in m.state_dict().items()} for k, m in ref.modules().items()}
    ckpt = {**states, "opt_text_encoder": torch.optim.Adam(ref.text_encoder.parameters()).state_dict(), "epoch": 12, "iter": 3400}
    path = root / "t2m" / "text_mot_match" / "model" / "finest.tar"
    path.parent.mkdir(parents=True)
    torch.save(ckpt, path)
    rng = np.random.default_rng(seed)
    mean, std = rng.normal(size=263).astype(np.float32), rng.uniform(0.5, 2, 263).astype(np.float32)
    stats = root / "stats"
    stats.mkdir()
    np.save(stats / "t2m_mean.npy", mean)
    np.save(stats / "t2m_std.npy", std)
    glove = root / "glove"
    glove.mkdir()
    vectors = rng.normal(size=(len(WORDS), 300)).astype(np.float32)
    np.save(glove / "our_vab_data.npy", vectors)
    (glove / "our_vab_words.pkl").write_bytes(pickle.dumps(WORDS))
    (glove / "our_vab_idx.pkl").write_bytes(pickle.dumps({w: i for i, w in enumerate(WORDS)}))
    return path, states, mean, std, vectors


def test_the_original_t2m_evaluator_loads_and_embeds_like_its_equations(tmp_path: Path) -> None:
    _path, states, mean, std, vectors = _write_t2m(tmp_path)
    ev = load_t2m(tmp_path / "t2m", glove_dir=tmp_path / "glove", stats_dir=tmp_path / "stats")
    assert ev.kind == "t2m" and ev.cfg.feature_dim == 263 and ev.cfg.coemb == 6 and ev.cfg.motion_hidden == 10
    # Motion: normalise with the evaluator's statistics, drop the contacts, pad to 196 frames,
    # two strided convolutions, then the GRU over length // 4 latents.
    rng = np.random.default_rng(3)
    feats = rng.normal(size=(50, 263)).astype(np.float32)
    x = torch.zeros(1, 196, 259)
    x[0, :50] = torch.from_numpy(((feats - mean) / std)[:, :-4])
    mv = states["movement_encoder"]
    h = F.leaky_relu(F.conv1d(x.permute(0, 2, 1), mv["main.0.weight"], mv["main.0.bias"], stride=2, padding=1), 0.2)
    h = F.leaky_relu(F.conv1d(h, mv["main.3.weight"], mv["main.3.bias"], stride=2, padding=1), 0.2)
    movements = F.linear(h.permute(0, 2, 1), mv["out_net.weight"], mv["out_net.bias"])[0, : 50 // 4]
    me = states["motion_encoder"]
    want = _head_ref(me, movements, me["hidden"][:, 0])
    np.testing.assert_allclose(ev.embed_motions([feats], [50])[0], want.detach().numpy(), atol=1e-5)
    # Text: GloVe vectors + POS one-hots through the text GRU over sos + tokens + eos.
    tokens = ["the/DET", "person/NOUN", "walk/VERB", "forward/ADV", "zzz/NOUN"]
    te = states["text_encoder"]
    rows = [WORDS.index(w) for w in ("sos", "the", "person", "walk", "forward", "unk", "eos")]
    pos = torch.zeros(7, 15)
    for i, tag in enumerate(["OTHER", "DET", "NOUN", "Act_VIP", "Loc_VIP", "OTHER", "OTHER"]):
        pos[i, POS_INDEX[tag]] = 1
    inp = torch.from_numpy(vectors[rows]) + F.linear(pos, te["pos_emb.weight"], te["pos_emb.bias"])
    want_t = _head_ref(te, inp, te["hidden"][:, 0])
    np.testing.assert_allclose(ev.embed_texts([tokens])[0], want_t.detach().numpy(), atol=1e-5)


def test_dataparallel_prefixes_and_a_bare_file_path_load(tmp_path: Path) -> None:
    path, states, *_ = _write_t2m(tmp_path)
    ckpt = torch.load(path, weights_only=True)
    for part in ("movement_encoder", "text_encoder", "motion_encoder"):
        ckpt[part] = {f"module.{k}": v for k, v in ckpt[part].items()}
    other = tmp_path / "finest.tar"
    torch.save(ckpt, other)
    ev = load_t2m(other, glove_dir=tmp_path / "glove", stats_dir=tmp_path / "stats")
    torch.testing.assert_close(ev.motion_encoder.hidden.data, states["motion_encoder"]["hidden"])


def test_t2m_files_that_do_not_fit_get_clear_errors(tmp_path: Path) -> None:
    path, *_ = _write_t2m(tmp_path)
    glove, stats = tmp_path / "glove", tmp_path / "stats"
    with pytest.raises(MissingResourceError, match="no T2M evaluator checkpoint"):
        load_t2m(tmp_path / "nowhere", glove_dir=glove, stats_dir=stats)
    with pytest.raises(MissingResourceError, match="--glove"):
        load_t2m(path, glove_dir=None, stats_dir=stats)
    (glove / "our_vab_words.pkl").rename(glove / "moved.pkl")
    with pytest.raises(MissingResourceError, match=r"our_vab_words\.pkl: missing; expected the GloVe word list"):
        load_t2m(path, glove_dir=glove, stats_dir=stats)
    (glove / "moved.pkl").rename(glove / "our_vab_words.pkl")
    with pytest.raises(MissingResourceError, match=r"t2m_mean\.npy and t2m_std\.npy"):
        load_t2m(path, glove_dir=glove, stats_dir=tmp_path / "glove")
    np.save(tmp_path / "kit_stats.npy", np.zeros(251))
    bad_stats = tmp_path / "bad_stats"
    bad_stats.mkdir()
    np.save(bad_stats / "t2m_mean.npy", np.zeros(251, dtype=np.float32))
    np.save(bad_stats / "t2m_std.npy", np.ones(251, dtype=np.float32))
    with pytest.raises(DataError, match="reads 263-dim features"):
        load_t2m(path, glove_dir=glove, stats_dir=bad_stats)
    torch.save({"text_encoder": {}}, tmp_path / "partial.tar")
    with pytest.raises(CheckpointError, match="movement_encoder"):
        load_t2m(tmp_path / "partial.tar", glove_dir=glove, stats_dir=stats)
    torch.save({"net": torch.nn.Linear(2, 2)}, tmp_path / "pickled.tar")  # a whole module: needs unpickling code
    with pytest.raises(CheckpointError, match="weights-only"):
        load_t2m(tmp_path / "pickled.tar", glove_dir=glove, stats_dir=stats)


class _Exploit:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_glove_pickles_never_run_code(tmp_path: Path) -> None:
    _write_t2m(tmp_path)
    glove = tmp_path / "glove"
    marker = tmp_path / "pwned"
    (glove / "our_vab_words.pkl").write_bytes(pickle.dumps([_Exploit(marker)]))
    with pytest.raises(DataError, match="refusing to unpickle"):
        GloveVectors.load(glove)
    assert not marker.exists()
    (glove / "our_vab_words.pkl").write_bytes(b"not a pickle")
    with pytest.raises(DataError, match="not a readable pickle"):
        GloveVectors.load(glove)
    (glove / "words.txt").write_text("\n".join(WORDS))  # the converted word list is preferred
    assert GloveVectors.load(glove).lookup(["walk", "nope"])[1] is None


# --- our evaluator checkpoints -------------------------------------------------------------


def test_our_evaluator_round_trips_and_refuses_other_data(tmp_path: Path) -> None:
    a = make_dataset(tmp_path / "a", n=8, frames=40, seed=0)
    b = make_dataset(tmp_path / "b", n=8, frames=40, seed=1)
    ev = Evaluator.build(PRESETS["tiny"], np.zeros(263), np.ones(263), dataset=dataset_fingerprint(a))
    ev.save(tmp_path / "ev")
    back = load_evaluator(tmp_path / "ev", load_words=False)
    assert back.identity == ev.identity and back.dataset["stats_sha256"] == dataset_fingerprint(a)["stats_sha256"]
    assert find_evaluator(a, tmp_path / "ev", load_words=False).identity == ev.identity
    with pytest.raises(CheckpointError, match="trained on another dataset"):
        find_evaluator(b, tmp_path / "ev", load_words=False)
    kit = tmp_path / "kit"
    for sub in ("new_joint_vecs", "texts"):
        (kit / sub).mkdir(parents=True)
    np.save(kit / "Mean.npy", np.zeros(251, dtype=np.float32))
    np.save(kit / "Std.npy", np.ones(251, dtype=np.float32))
    (kit / "train.txt").write_text("x\n")
    with pytest.raises(CheckpointError, match=r"reads 263-dim features, but .*kit holds 251-dim"):
        find_evaluator(kit, tmp_path / "ev", load_words=False)
    with pytest.raises(MissingResourceError, match="ikmo train evaluator --data"):
        find_evaluator(b, None, load_words=False)
    with pytest.raises(CheckpointError, match=r"missing config\.json"):
        load_evaluator(tmp_path / "a")
