"""The PaliGemma backbone: a local Hugging Face PaliGemma checkpoint with one token per action.

This is the paper's model: SigLIP image tokens, then one token per action from a new linear
projection P (``action_projector``: act_dim -> d_model, with bias), then ``<bos> question "\\n"``,
then the answer. PaliGemma's prefix-LM attention is bidirectional over image + actions + question
and causal over the answer; padded actions are dropped from attention (and do not shift the
positions of the question). p(yes) is read one position before the answer, i.e. at the ``"\\n"``
token, from the LM head rows of the tokenizer's "no" and "yes" tokens, and normalised over those
two answers only (the authors used the whole-vocabulary softmax; a {no, yes} classifier gives a
calibrated yes/no probability and the same training signal as the answer-token cross-entropy
restricted to the two answers).

The network exposes the interface :class:`swmctl.model.swm.SemanticWorldModel` uses for the
embedded backbone: ``encode_image(pixel_values)`` once per image, then
``forward(features, image_index, ids, attention_mask, actions, action_mask) -> {"logits": (Q, 2)}``.

Checkpoints are loaded from a local folder only (never downloaded) and saved as safetensors. With
LoRA (peft) the language model's attention and MLP projections get adapters; the action
projection is outside the adapted modules and stays fully trainable. A LoRA checkpoint holds the
frozen base with the trained action projection in ``model.safetensors`` and the adapters in
``adapter/`` (peft's layout; a subfolder, because transformers' ``from_pretrained`` would try to
attach an ``adapter_config.json`` found next to ``config.json`` on its own).
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn as nn
from peft import LoraConfig, get_peft_model_state_dict, inject_adapter_in_model, set_peft_model_state_dict
from safetensors.torch import load_file, save_file
from transformers import AutoTokenizer, PaliGemmaForConditionalGeneration
from transformers.utils import logging as hf_logging

from swmctl.errors import SwmctlError
from swmctl.model.tokenizer import answer_ids

ADAPTER_DIR = "adapter"
ADAPTER_WEIGHTS = "adapter_model.safetensors"
# The Gemma decoder's attention and MLP projections. A regex, because SigLIP's attention uses the
# same q_proj / k_proj / v_proj names and the vision tower stays frozen under LoRA.
LORA_TARGETS = r"model\.language_model\.layers\.\d+\.(self_attn\.(q|k|v|o)_proj|mlp\.(gate|up|down)_proj)"
# Options of this backbone in TrainConfig.model (the rest of a PaliGemma comes from its checkpoint).
OPTIONS = {"max_actions": 32, "max_question_len": 48, "lora_r": 16, "lora_alpha": 16, "lora_dropout": 0.0}


class PromptTokenizer:
    """The checkpoint's own tokenizer, producing PaliGemma prompts ``<bos> question "\\n"``.

    Called like a Hugging Face tokenizer (``tok(questions, padding=True, truncation=True,
    max_length=L, return_tensors="pt")``, right padding), so the batcher and the scorer need not
    know the prompt format; everything else (``save_pretrained``, ``convert_tokens_to_ids``, ...)
    is the wrapped tokenizer's.
    """

    def __init__(self, tokenizer: Any):
        if tokenizer.bos_token_id is None:
            raise SwmctlError("the checkpoint's tokenizer has no <bos> token")
        self.tokenizer = tokenizer
        self.suffix = list(tokenizer("\n", add_special_tokens=False)["input_ids"])
        self.pad_id = tokenizer.pad_token_id if tokenizer.pad_token_id is not None else 0

    def __call__(self, texts: Sequence[str], padding: bool = True, truncation: bool = True,
                 max_length: int | None = None, return_tensors: str = "pt") -> dict[str, torch.Tensor]:
        """Always pads to the longest prompt; truncation shortens the question, never <bos> or "\\n"."""
        if return_tensors != "pt":
            raise ValueError("PromptTokenizer returns torch tensors only")
        texts = [texts] if isinstance(texts, str) else list(texts)
        body = self.tokenizer(texts, add_special_tokens=False)["input_ids"]
        room = max_length - 1 - len(self.suffix) if truncation and max_length is not None else None
        rows = [[self.tokenizer.bos_token_id, *b[:room], *self.suffix] for b in body]
        ids = torch.full((len(rows), max(map(len, rows))), self.pad_id, dtype=torch.long)
        mask = torch.zeros(ids.shape, dtype=torch.long)
        for i, r in enumerate(rows):
            ids[i, :len(r)] = torch.tensor(r)
            mask[i, :len(r)] = 1
        return {"input_ids": ids, "attention_mask": mask}

    def __len__(self) -> int:
        return len(self.tokenizer)

    def __getattr__(self, name: str) -> Any:
        if name == "tokenizer":  # not set yet (e.g. while unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.tokenizer, name)


class PaliGemmaSWM(PaliGemmaForConditionalGeneration):
    """PaliGemma + ``action_projector``; answers yes/no questions about the state after the actions.

    The config is the checkpoint's ``PaliGemmaConfig`` plus the world-model keys (stored in
    config.json): ``action_dim``, ``max_actions``, ``max_question_len``, ``image_size`` (h, w),
    ``image_mean`` / ``image_std`` (the SigLIP normalisation), ``answer_token_ids`` (no, yes) and
    ``n_roles`` (only the size of the batcher's training-time targets, which this model ignores).
    """

    def __init__(self, config: Any):
        super().__init__(config)
        self.action_projector = nn.Linear(config.action_dim, config.text_config.hidden_size)
        self.post_init()

    def encode_image(self, pixel_values: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) in [0, 1] at ``config.image_size`` -> image tokens (B, N, d_model)."""
        mean = torch.tensor(self.config.image_mean, device=pixel_values.device).view(1, 3, 1, 1)
        std = torch.tensor(self.config.image_std, device=pixel_values.device).view(1, 3, 1, 1)
        x = ((pixel_values - mean) / std).to(self.model.vision_tower.dtype)
        return self.model.get_image_features(x).pooler_output

    def reset_action_projector(self) -> None:
        """Initialise P so that an action token starts at the scale of a (scaled) word embedding:
        a new token far smaller than the rest of the sequence would barely move the residual stream."""
        emb = self.get_input_embeddings()
        rms = float(emb.weight.detach().float().pow(2).mean().sqrt()) * float(getattr(emb, "scalar_embed_scale", 1.0))
        # normalised actions are roughly uniform in [-1, 1]: E[a^2] = 1/3 per dimension
        nn.init.normal_(self.action_projector.weight, std=rms * (3.0 / self.config.action_dim) ** 0.5)
        nn.init.zeros_(self.action_projector.bias)

    def forward(self, image_features: torch.Tensor, image_index: torch.Tensor, input_ids: torch.Tensor,
                attention_mask: torch.Tensor, actions: torch.Tensor, action_mask: torch.Tensor,
                answer_ids: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Answer logits over (no, yes) for Q (image, actions, prompt) triples.

        ``image_features`` (B, N, d) from :meth:`encode_image`; ``image_index`` (Q,) picks each
        row's image; ``input_ids`` / ``attention_mask`` (Q, L) prompts from :class:`PromptTokenizer`
        (right-padded); ``actions`` (Q, T, act_dim) normalised, ``action_mask`` (Q, T) True where an
        action exists (T may be 0). ``answer_ids`` (Q, La), optional, are appended as the causal
        answer part (they cannot change the logits, which are read before the answer); returned
        ``hidden_states`` (Q, N + T + L [+ La], d) are the decoder's last layer.
        """
        feats = image_features[image_index]
        q, n = feats.shape[:2]
        dev, dtype = feats.device, feats.dtype
        parts = [feats, self.action_projector(actions.to(dev, dtype)),
                 self.get_input_embeddings()(input_ids.to(dev)).to(dtype)]  # Gemma scales words by sqrt(d) itself
        keep = [torch.ones(q, n, dtype=torch.long, device=dev), action_mask.to(dev).long(),
                attention_mask.to(dev).long()]
        if answer_ids is not None:
            parts.append(self.get_input_embeddings()(answer_ids.to(dev)).to(dtype))
            keep.append(torch.ones(answer_ids.shape, dtype=torch.long, device=dev))
        mask = torch.cat(keep, 1)
        # 0 = prefix (bidirectional block), 1 = answer (causal); pads are masked out as keys anyway
        token_type = torch.zeros_like(mask)
        if answer_ids is not None:
            token_type[:, -answer_ids.shape[1]:] = 1
        # 1-based like PaliGemma's; counting only kept tokens, so padded actions do not shift the
        # question (a prefix of a padded candidate scores exactly like the shorter sequence)
        position_ids = mask.cumsum(1)
        out = self.model(inputs_embeds=torch.cat(parts, 1), attention_mask=mask, position_ids=position_ids,
                         token_type_ids=token_type, use_cache=False)
        hidden = out.last_hidden_state
        read = n + actions.shape[1] + attention_mask.to(dev).long().sum(1) - 1  # the "\n" before the answer
        h = hidden[torch.arange(q, device=dev), read]
        head = self.lm_head.weight[list(self.config.answer_token_ids)]  # rows of "no", "yes"
        logits = h @ head.T
        cap = getattr(self.config.get_text_config(), "final_logit_softcapping", None)
        if cap:  # PaliGemma 2 (Gemma 2) soft-caps its logits
            logits = torch.tanh(logits / cap) * cap
        return {"logits": logits.float(), "hidden_states": hidden}

    def save_pretrained(self, save_directory: str | os.PathLike, **kwargs: Any) -> None:
        """config.json + model.safetensors; with LoRA the frozen base (PaliGemma's own key names,
        with the trained action projection) there and the adapters in ``adapter/``."""
        lora = getattr(self, "peft_config", None)
        if not lora:
            super().save_pretrained(save_directory, **kwargs)
            return
        base = {k.replace(".base_layer.", "."): v for k, v in self.state_dict().items() if "lora_" not in k}
        super().save_pretrained(save_directory, state_dict=base, **kwargs)
        adapter = Path(save_directory) / ADAPTER_DIR
        adapter.mkdir(parents=True, exist_ok=True)
        lora["default"].save_pretrained(str(adapter))
        save_file({k: v.detach().contiguous() for k, v in get_peft_model_state_dict(self).items()},
                  str(adapter / ADAPTER_WEIGHTS), metadata={"format": "pt"})

    @property
    def lora(self) -> bool:
        return bool(getattr(self, "peft_config", None))


def add_lora(network: PaliGemmaSWM, config: LoraConfig) -> PaliGemmaSWM:
    """Inject LoRA adapters in place (peft freezes everything else), then unfreeze the action
    projection: it is new, so it must be learnt in full."""
    inject_adapter_in_model(config, network)
    network.action_projector.requires_grad_(True)
    return network


def lora_config(r: int, alpha: float, dropout: float) -> LoraConfig:
    return LoraConfig(r=int(r), lora_alpha=alpha, lora_dropout=float(dropout), target_modules=LORA_TARGETS)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence transformers' load report (the new action projection is *expected* to be missing
    from a base checkpoint; other missing weights are checked and raised as one-line errors)."""
    level = hf_logging.get_verbosity()
    hf_logging.set_verbosity_error()
    try:
        yield
    finally:
        hf_logging.set_verbosity(level)


def check_base_model(path: str | os.PathLike) -> Path:
    """A local PaliGemma checkpoint folder: config.json of model_type "paligemma", safetensors
    weights and a tokenizer. Raises one-line :class:`SwmctlError` s."""
    p = Path(path)
    if not p.exists():
        raise SwmctlError(f"no such base model folder: {p}")
    if not p.is_dir():
        raise SwmctlError(f"--base-model must be a local checkpoint folder, {p} is a file")
    if not (p / "config.json").is_file():
        raise SwmctlError(f"{p} is not a Hugging Face checkpoint (config.json missing)")
    try:
        model_type = json.loads((p / "config.json").read_text()).get("model_type")
    except (OSError, json.JSONDecodeError, AttributeError) as e:
        raise SwmctlError(f"cannot read {p / 'config.json'}: {e}") from None
    if model_type != "paligemma":
        raise SwmctlError(f"{p} is not a PaliGemma checkpoint (config.json model_type is {model_type!r})")
    if not ((p / "model.safetensors").is_file() or (p / "model.safetensors.index.json").is_file()):
        raise SwmctlError(f"{p} has no safetensors weights (model.safetensors or model.safetensors.index.json); "
                          "pickled .bin weights are never loaded")
    if not ((p / "tokenizer.json").is_file() or (p / "tokenizer.model").is_file()):
        raise SwmctlError(f"{p} has no tokenizer (tokenizer.json or tokenizer.model)")
    return p


def _load_tokenizer(path: Path) -> PromptTokenizer:
    try:
        return PromptTokenizer(AutoTokenizer.from_pretrained(str(path), local_files_only=True))
    except (OSError, ValueError) as e:
        raise SwmctlError(f"cannot load the tokenizer of {path}: {str(e).splitlines()[0]}") from None


def _from_pretrained(path: Path, **kwargs: Any) -> tuple[PaliGemmaSWM, dict[str, Any]]:
    try:
        with _quiet():
            return PaliGemmaSWM.from_pretrained(str(path), local_files_only=True, use_safetensors=True,
                                                dtype=torch.float32, output_loading_info=True, **kwargs)
    except (OSError, RuntimeError, ValueError, KeyError) as e:
        raise SwmctlError(f"cannot load the PaliGemma weights in {path}: {str(e).strip().splitlines()[0]}") from None


def from_base(path: str | os.PathLike, action_dim: int, lora: bool = False,
              **options: Any) -> tuple[PaliGemmaSWM, PromptTokenizer]:
    """A new world model on a local PaliGemma checkpoint (weights loaded in float32 for training).

    ``options``: :data:`OPTIONS` (``max_actions``, ``max_question_len`` and, with ``lora``,
    ``lora_r`` / ``lora_alpha`` / ``lora_dropout``).
    """
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        raise SwmctlError(f"unknown PaliGemma model option(s) {', '.join(unknown)}; known: {', '.join(OPTIONS)}")
    opts = {**OPTIONS, **options}
    p = check_base_model(path)
    tok = _load_tokenizer(p)
    from transformers import PaliGemmaConfig

    try:
        cfg = PaliGemmaConfig.from_pretrained(str(p), local_files_only=True)
    except (OSError, ValueError, TypeError) as e:
        raise SwmctlError(f"cannot read the PaliGemma config in {p}: {str(e).splitlines()[0]}") from None
    size = int(cfg.vision_config.image_size)
    mean, std = [0.5] * 3, [0.5] * 3  # SigLIP's, unless the checkpoint's processor says otherwise
    if (p / "preprocessor_config.json").is_file():
        pre = json.loads((p / "preprocessor_config.json").read_text())
        mean, std = list(pre.get("image_mean", mean)), list(pre.get("image_std", std))
    cfg.update({"action_dim": int(action_dim), "max_actions": int(opts["max_actions"]),
                "max_question_len": int(opts["max_question_len"]), "image_size": [size, size],
                "image_mean": mean, "image_std": std, "answer_token_ids": list(answer_ids(tok)), "n_roles": 2})
    net, info = _from_pretrained(p, config=cfg)
    missing = [k for k in info.get("missing_keys", []) if not k.startswith("action_projector.")]
    if missing:
        raise SwmctlError(f"{p} is missing {len(missing)} PaliGemma weight(s), e.g. {sorted(missing)[0]}")
    net.reset_action_projector()
    if lora:
        add_lora(net, lora_config(opts["lora_r"], opts["lora_alpha"], opts["lora_dropout"]))
    return net, tok


def load_network(path: str | os.PathLike) -> tuple[PaliGemmaSWM, PromptTokenizer]:
    """A world-model checkpoint written by :meth:`PaliGemmaSWM.save_pretrained` (with its adapters)."""
    p = Path(path)
    net, info = _from_pretrained(p)
    if info.get("missing_keys"):
        raise SwmctlError(f"{p} is missing weights, e.g. {sorted(info['missing_keys'])[0]}")
    adapter = p / ADAPTER_DIR
    if adapter.is_dir():
        try:
            add_lora(net, LoraConfig.from_pretrained(str(adapter)))
            result = set_peft_model_state_dict(net, load_file(str(adapter / ADAPTER_WEIGHTS)))
        except (OSError, ValueError) as e:
            raise SwmctlError(f"cannot load the LoRA adapters in {adapter}: {str(e).splitlines()[0]}") from None
        lost = [k for k in result.missing_keys if "lora_" in k]
        if lost:
            raise SwmctlError(f"{adapter} is missing adapter weights, e.g. {lost[0]}")
    return net, _load_tokenizer(p)
