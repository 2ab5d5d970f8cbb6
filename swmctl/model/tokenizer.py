"""A small word-level tokenizer for the embedded world model, built locally from question text.

No download: the vocabulary is every word of the paraphrase templates, of the SAQA questions a
model is trained on and of the object names of every world, plus the answer words.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from pathlib import Path

from tokenizers import Regex, Tokenizer, models, normalizers, pre_tokenizers
from transformers import PreTrainedTokenizerFast

from swmctl.errors import SwmctlError

PAD, UNK, BOS, EOS, SEP = "[PAD]", "[UNK]", "[BOS]", "[EOS]", "[SEP]"
SPECIALS = [PAD, UNK, BOS, EOS, SEP]
ANSWERS = ["yes", "no"]
# Object and direction words of both worlds, so a tokenizer trained on one block set still has ids
# for the other's (e.g. "purple" in LangTable's out-of-distribution set).
WORLD_WORDS = ("red blue green yellow purple moon cube pentagon star robotic robot peg gripper "
               "left right up down above below top bottom centre center upper lower").split()
_SLOT = re.compile(r"\{[^}]*\}")
_WORD = re.compile(r"\w+|[^\w\s]")


def words_of(text: str) -> list[str]:
    """The words the tokenizer sees (lower-cased; slots such as ``{a}`` removed)."""
    return _WORD.findall(_SLOT.sub(" ", text.lower()))


def build_tokenizer(texts: Iterable[str], colour_bins: int = 0) -> PreTrainedTokenizerFast:
    """A word-level tokenizer whose vocabulary covers ``texts`` (templates and questions).

    With ``colour_bins`` (the colour prior, :mod:`swmctl.model.colour_prior`) its normaliser
    replaces every chromatic CSS4 colour name by the token of its hue bin (``hue00`` ...), so a
    colour word no training question used still has a token, and the hue tokens are the last
    ``colour_bins`` ids of the vocabulary, in bin order.
    """
    vocab_words: set[str] = set(WORLD_WORDS) | set(ANSWERS)
    for t in texts:
        vocab_words.update(words_of(t))
    steps: list = [normalizers.Lowercase()]
    hue_words: list[str] = []
    if colour_bins:
        from swmctl.model.colour_prior import colour_words_by_bin, hue_token

        for k, names in sorted(colour_words_by_bin(colour_bins).items()):
            pattern = r"\b(?:" + "|".join(re.escape(n) for n in sorted(names, key=len, reverse=True)) + r")\b"
            steps.append(normalizers.Replace(Regex(pattern), hue_token(k)))
        hue_words = [hue_token(k) for k in range(colour_bins)]
        vocab_words = {w for w in vocab_words if not re.fullmatch(r"hue\d+", w)}
    vocab = {tok: i for i, tok in enumerate(SPECIALS)}
    for w in sorted(vocab_words):
        vocab.setdefault(w, len(vocab))
    for w in hue_words:
        vocab.setdefault(w, len(vocab))
    core = Tokenizer(models.WordLevel(vocab=vocab, unk_token=UNK))
    core.normalizer = normalizers.Sequence(steps) if len(steps) > 1 else steps[0]
    core.pre_tokenizer = pre_tokenizers.Whitespace()
    tok = PreTrainedTokenizerFast(tokenizer_object=core, pad_token=PAD, unk_token=UNK, bos_token=BOS,
                                  eos_token=EOS, sep_token=SEP)
    tok.padding_side = "right"
    return tok


def load_tokenizer(path: str | os.PathLike) -> PreTrainedTokenizerFast:
    p = Path(path)
    if not (p / "tokenizer.json").is_file():
        raise SwmctlError(f"no tokenizer in {p} (tokenizer.json missing)")
    try:
        return PreTrainedTokenizerFast.from_pretrained(str(p), local_files_only=True)
    except Exception as e:  # noqa: BLE001 - the tokenizers library raises many kinds for a bad file
        msg = (str(e).strip().splitlines() or [""])[0][:200]
        raise SwmctlError(f"cannot read the tokenizer {p / 'tokenizer.json'}: {type(e).__name__}: {msg}") from None


def hue_token_ids(tok: PreTrainedTokenizerFast, bins: int) -> list[int]:
    """Ids of the colour prior's hue tokens ``hue00`` .. in bin order."""
    from swmctl.model.colour_prior import hue_token

    ids = tok.convert_tokens_to_ids([hue_token(k) for k in range(bins)])
    if tok.unk_token_id in ids:
        raise SwmctlError("the tokenizer has no hue tokens; it was built without the colour prior")
    return [int(i) for i in ids]


def answer_ids(tok: PreTrainedTokenizerFast) -> tuple[int, int]:
    """Token ids of "no" and "yes" (looked up, never hard-coded)."""
    ids = tok.convert_tokens_to_ids(["no", "yes"])
    if tok.unk_token_id in ids:
        raise SwmctlError("the tokenizer has no 'yes'/'no' tokens")
    return int(ids[0]), int(ids[1])
