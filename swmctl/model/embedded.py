"""The embedded world model: small, trained from scratch on a CPU, differentiable in the actions.

Inputs and output are those of the paper's model: the current image, one projected embedding per
action (``action_projector``: act_dim -> d_model), the question text; p(answer) from a classifier
over the answer vocabulary. Inside, the question acts *multiplicatively* on the image (a tiny
late-fusion transformer cannot learn opposite questions about one image, see
shared/reference/models-on-cpu.md):

1. a conv encoder (with x/y coordinate channels) turns the image into a feature map; it does not
   depend on the question, so one image is encoded once for all its questions and candidates;
2. the question encoder yields a question vector and ``n_roles`` role vectors (the objects the
   question names); each role, and one learned query for the robot, attends over the feature map
   (query . key products: the multiplicative path) giving a pooled feature and an expected
   position per object;
3. a dynamics transformer reads the object tokens and one token per action and updates the
   objects' features and positions to the state after the actions;
4. an answer head, FiLM-modulated by the question, reads the current and predicted object
   features and positions and classifies the answer.
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
from transformers import PretrainedConfig, PreTrainedModel

from swmctl.model import colour_prior
from swmctl.model.colour_prior import BINS as HUE_BINS
from swmctl.utils.coords import with_coordinates


class EmbeddedSWMConfig(PretrainedConfig):
    model_type = "swm_embedded"

    def __init__(self, vocab_size: int = 64, action_dim: int = 2, max_actions: int = 32,
                 image_size: tuple[int, int] = (90, 160), d_model: int = 64, conv_channels: int = 64,
                 question_layers: int = 2, dynamics_layers: int = 2, n_heads: int = 4, n_roles: int = 2,
                 max_question_len: int = 32, head_hidden: int = 256, n_answers: int = 2,
                 pad_token_id: int = 0, compositional_roles: bool = False, action_path: bool = False,
                 colour_prior: bool = False, colour_bins: int = HUE_BINS, hue_token_ids: list[int] | None = None,
                 path_head: bool = False, **kwargs):
        self.vocab_size = vocab_size
        # Colour words mean their RGB value (swmctl.model.colour_prior): hue tokens share one learned
        # embedding, and a role's attention logits gain a fixed hue match between its colour word
        # and each pixel, so colours no training question named are still found.
        self.colour_prior = colour_prior
        self.colour_bins = colour_bins
        self.hue_token_ids = list(hue_token_ids) if hue_token_ids is not None else None
        # Role vectors as attention-weighted sums of the (context-free) word embeddings instead of
        # the question transformer's outputs: a role's query is then linear in its words, so the
        # attention logits of "blue star" are those of "blue" plus those of "star", and colour /
        # shape pairs never seen together can still be found.
        self.compositional_roles = compositional_roles
        # Each action token also carries the running sum of the actions so far (the planned peg
        # or gripper path relative to its start): a function of the actions alone, it tells the
        # dynamics where the robot is at every step instead of leaving the integration to
        # attention, which is what deciding contact with a block needs.
        self.action_path = action_path
        # A head on the dynamics' action tokens predicts every object's image position after each
        # action (trained on the per-step states, TrainConfig.path_weight): contact between two
        # pushed blocks is decided along the way, and only the end position was supervised.
        self.path_head = path_head
        self.action_dim = action_dim
        self.max_actions = max_actions
        self.image_size = list(image_size)
        self.d_model = d_model
        self.conv_channels = conv_channels
        self.question_layers = question_layers
        self.dynamics_layers = dynamics_layers
        self.n_heads = n_heads
        self.n_roles = n_roles
        self.max_question_len = max_question_len
        self.head_hidden = head_hidden
        self.n_answers = n_answers
        super().__init__(pad_token_id=pad_token_id, **kwargs)


def _group_norm(c: int) -> nn.GroupNorm:
    return nn.GroupNorm(8, c)


def _encoder_layer(d: int, heads: int) -> nn.TransformerEncoderLayer:
    return nn.TransformerEncoderLayer(d, heads, 4 * d, dropout=0.0, batch_first=True, norm_first=True)


class ConvEncoder(nn.Module):
    """Image (B, 3, H, W) in [0, 1] -> feature map (B, C, H/4, W/4)."""

    def __init__(self, c: int):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(5, 32, 3, 2, 1), _group_norm(32), nn.ReLU(),
            nn.Conv2d(32, c, 3, 2, 1), _group_norm(c), nn.ReLU(),
            nn.Conv2d(c, c, 3, 1, 1), _group_norm(c), nn.ReLU(),
            nn.Conv2d(c, c, 3, 1, 1), _group_norm(c), nn.ReLU(),
            nn.Conv2d(c, c, 1))

    def forward(self, img: torch.Tensor) -> torch.Tensor:
        return self.net(with_coordinates(img))


class QuestionEncoder(nn.Module):
    """Token ids (Q, L) -> question vector (Q, d) and role vectors (Q, R, d)."""

    def __init__(self, cfg: EmbeddedSWMConfig):
        super().__init__()
        d = cfg.d_model
        self.embed = nn.Embedding(cfg.vocab_size, d, padding_idx=cfg.pad_token_id)
        self.pos = nn.Embedding(cfg.max_question_len, d)
        self.encoder = nn.TransformerEncoder(_encoder_layer(d, cfg.n_heads), cfg.question_layers,
                                             enable_nested_tensor=False)
        self.roles = nn.Parameter(torch.randn(cfg.n_roles, d) * 0.5)
        self.compositional = bool(getattr(cfg, "compositional_roles", False))
        self.colour_prior = bool(getattr(cfg, "colour_prior", False))
        if self.colour_prior:
            hue_ids = getattr(cfg, "hue_token_ids", None)
            if not hue_ids or len(hue_ids) != cfg.colour_bins:
                raise ValueError(f"colour_prior needs hue_token_ids for {cfg.colour_bins} bins")
            # token id -> bin (-1: not a colour word); the learned path sees every hue as hue00
            bin_of = torch.full((cfg.vocab_size,), -1, dtype=torch.long)
            bin_of[torch.tensor(hue_ids)] = torch.arange(cfg.colour_bins)
            table = torch.zeros(cfg.vocab_size, cfg.colour_bins)
            table[torch.tensor(hue_ids)] = colour_prior.word_weights(cfg.colour_bins)
            # persistent: from_pretrained leaves non-persistent buffers uninitialised
            self.register_buffer("bin_of", bin_of)
            self.register_buffer("hue_table", table)
            self.shared_hue_id = int(hue_ids[0])

    def learned_ids(self, ids: torch.Tensor) -> torch.Tensor:
        """``ids`` with every hue token replaced by one shared id (the colour prior's learned path)."""
        if not self.colour_prior:
            return ids
        return torch.where(self.bin_of[ids] >= 0, torch.full_like(ids, self.shared_hue_id), ids)

    def forward(self, ids: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Question vector (Q, d), role vectors (Q, R, d) and, with the colour prior, each role's
        colour as weights over the hue bins (Q, R, bins): its attention over the hue tokens."""
        pad = ~mask
        raw = ids
        ids = self.learned_ids(ids)
        words = self.embed(ids)
        x = self.encoder(words + self.pos(torch.arange(ids.shape[1], device=ids.device)), src_key_padding_mask=pad)
        att = torch.einsum("rd,qld->qrl", self.roles, x) / math.sqrt(x.shape[-1])
        att = att.masked_fill(pad[:, None], float("-inf")).softmax(-1)
        roles = torch.einsum("qrl,qld->qrd", att, words if self.compositional else x)
        keep = mask.unsqueeze(-1).to(x.dtype)
        q = (x * keep).sum(1) / keep.sum(1).clamp(min=1.0)
        colours = torch.einsum("qrl,qlk->qrk", att, self.hue_table[raw]) if self.colour_prior else None
        return q, roles, colours


class EmbeddedSWM(PreTrainedModel):
    config_class = EmbeddedSWMConfig
    base_model_prefix = "swm"
    main_input_name = "pixel_values"

    def __init__(self, config: EmbeddedSWMConfig):
        super().__init__(config)
        d, c = config.d_model, config.conv_channels
        self.image_encoder = ConvEncoder(c)
        self.key = nn.Conv2d(c, d, 1)
        self.value = nn.Conv2d(c, d, 1)
        self.question_encoder = QuestionEncoder(config)
        self.role_query = nn.Linear(d, d)
        self.robot_query = nn.Parameter(torch.randn(d) * 0.5)
        # the colour prior's one learned number: how much a hue match adds to a role's attention logit
        self.colour_log_scale = nn.Parameter(torch.tensor(math.log(20.0))) if config.colour_prior else None
        self.object_in = nn.Linear(d + 2, d)
        self.action_projector = nn.Linear(config.action_dim, d)  # one token per action (the paper's P)
        self.path_projector = nn.Linear(config.action_dim, d) if getattr(config, "action_path", False) else None
        self.step_embed = nn.Embedding(config.max_actions + 1, d)
        self.kind_embed = nn.Embedding(config.n_roles + 2, d)  # roles..., robot, action
        self.dynamics = nn.TransformerEncoder(_encoder_layer(d, config.n_heads), config.dynamics_layers,
                                              enable_nested_tensor=False)
        self.delta = nn.Linear(d, 2)
        self.path_delta = nn.Linear(d, 2 * (config.n_roles + 1)) if getattr(config, "path_head", False) else None
        n_obj = config.n_roles + 1
        # q, object features, positions now / after / moved, the A-B offsets, offsets to the robot
        head_in = d + n_obj * d + 6 * n_obj + (4 if n_obj > 2 else 0) + 4 * (n_obj - 1)
        self.head_in = nn.Linear(head_in, config.head_hidden)
        self.film = nn.Linear(d, 2 * config.head_hidden)
        # Bag-of-words gates: every word scales the head's units on its own, so two questions that
        # differ by one word ("left" / "right") get clearly different gates from the first step and
        # their gradients do not cancel.
        self.word_gate = nn.Embedding(config.vocab_size, 2 * config.head_hidden, padding_idx=config.pad_token_id)
        nn.init.normal_(self.word_gate.weight, std=0.3)
        with torch.no_grad():
            self.word_gate.weight[config.pad_token_id].zero_()
        self.head = nn.Sequential(nn.ReLU(), nn.Linear(config.head_hidden, config.head_hidden), nn.ReLU(),
                                  nn.Linear(config.head_hidden, config.n_answers))
        self.post_init()

    # -- the image part, computed once per image ------------------------------------------------
    def encode_image(self, pixel_values: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 3, H, W) in [0, 1] -> keys and values (B, d, h, w)."""
        f = self.image_encoder(pixel_values)
        keys = self.key(f)
        if self.colour_log_scale is not None:  # fixed hue features as extra key channels
            hues = colour_prior.pixel_features(pixel_values, tuple(keys.shape[2:]), self.config.colour_bins)
            keys = torch.cat([keys, hues], 1)
        return keys, self.value(f)

    @staticmethod
    def _attend(keys: torch.Tensor, values: torch.Tensor, queries: torch.Tensor, image_index: torch.Tensor,
                return_weights: bool = False) -> tuple[torch.Tensor, ...]:
        """Each query attends over its image's feature map.

        keys/values (B, d, h, w); queries (Q, R, d); image_index (Q,). Queries are grouped per
        image so that attention is one matrix product per image, instead of gathering a copy of
        the feature map for every query (10x slower on a CPU). Returns pooled features (Q, R, d)
        and expected positions (Q, R, 2), and with ``return_weights`` also the softmax weights
        (Q, R, h*w) that produced them (the same tensor, so the outputs do not change).
        """
        b, _, h, w = keys.shape
        d = values.shape[1]  # keys may carry extra fixed channels (the colour prior's hues)
        qn, r, _ = queries.shape
        counts = torch.bincount(image_index, minlength=b)
        offsets = torch.cumsum(counts, 0) - counts
        order = torch.argsort(image_index, stable=True)
        img = image_index[order]
        slot = torch.arange(qn, device=keys.device) - offsets[img]
        grouped = queries.new_zeros(b, int(counts.max()) if qn else 0, r, queries.shape[-1])
        grouped[img, slot] = queries[order]
        grouped = grouped.flatten(1, 2)  # (B, K*R, d)
        weights = (torch.einsum("bkd,bdn->bkn", grouped, keys.flatten(2)) / math.sqrt(d)).softmax(-1)
        pooled = torch.einsum("bkn,bdn->bkd", weights, values.flatten(2))
        ys = torch.linspace(-1, 1, h, device=keys.device, dtype=keys.dtype).view(h, 1).expand(h, w).reshape(-1)
        xs = torch.linspace(-1, 1, w, device=keys.device, dtype=keys.dtype).view(1, w).expand(h, w).reshape(-1)
        coords = torch.stack([weights @ ys, weights @ xs], -1)  # (B, K*R, 2)
        pooled = pooled.view(b, -1, r, d)[img, slot]
        coords = coords.view(b, -1, r, 2)[img, slot]
        inverse = torch.empty_like(order)
        inverse[order] = torch.arange(qn, device=keys.device)
        if return_weights:
            return pooled[inverse], coords[inverse], weights.view(b, -1, r, h * w)[img, slot][inverse]
        return pooled[inverse], coords[inverse]

    def forward(self, image_features: tuple[torch.Tensor, torch.Tensor], image_index: torch.Tensor,
                input_ids: torch.Tensor, attention_mask: torch.Tensor, actions: torch.Tensor,
                action_mask: torch.Tensor, return_attention: bool = False) -> dict[str, torch.Tensor]:
        """Answer logits for Q (image, actions, question) triples.

        ``image_features`` from :meth:`encode_image` for B images; ``image_index`` (Q,) picks each
        triple's image; ``actions`` (Q, T, act_dim) normalised to [-1, 1] with ``action_mask``
        (Q, T) True where an action exists (T may be 0: zero-horizon questions). With
        ``return_attention`` the output also holds ``attention`` (Q, n_roles + 1, h, w): each role
        query's and the robot query's softmax weights over the feature map (each sums to 1).
        """
        keys, values = image_features
        q, roles, colours = self.question_encoder(input_ids, attention_mask.bool())
        queries = torch.cat([self.role_query(roles), self.robot_query.expand(q.shape[0], 1, -1)], 1)
        if colours is not None:  # logit += scale * <role colour, pixel hues> (the robot has no colour)
            scale = self.colour_log_scale.exp() * math.sqrt(self.config.d_model)
            colours = torch.cat([colours, colours.new_zeros(colours.shape[0], 1, colours.shape[2])], 1)
            queries = torch.cat([queries, scale * colours], -1)
        attended = self._attend(keys, values, queries, image_index, return_weights=return_attention)
        pooled, now = attended[0], attended[1]  # (Q, n_obj, d), (Q, n_obj, 2)
        n_obj = queries.shape[1]
        obj = self.object_in(torch.cat([pooled, now], -1)) + self.kind_embed.weight[:n_obj]
        qn, t = actions.shape[:2]
        steps = torch.arange(1, t + 1, device=actions.device).clamp(max=self.config.max_actions)
        act = self.action_projector(actions) + self.step_embed(steps) + self.kind_embed.weight[n_obj]
        if self.path_projector is not None:
            # actions are zero-padded past each row's length, so the running sum stops there
            act = act + self.path_projector(torch.cumsum(actions * action_mask.unsqueeze(-1).to(actions.dtype), 1) / 8.0)
        pad = torch.cat([torch.zeros(qn, n_obj, dtype=torch.bool, device=actions.device), ~action_mask.bool()], 1)
        tokens = self.dynamics(torch.cat([obj, act], 1), src_key_padding_mask=pad)
        out = tokens[:, :n_obj]
        future = now + self.delta(out)
        rel_now = now[:, :-1] - now[:, -1:]  # every named object relative to the robot
        rel_future = future[:, :-1] - future[:, -1:]
        x = torch.cat([q, out.flatten(1), now.flatten(1), future.flatten(1), (future - now).flatten(1),
                       (now[:, :1] - now[:, 1:2]).flatten(1) if n_obj > 2 else now.new_zeros(qn, 0),
                       (future[:, :1] - future[:, 1:2]).flatten(1) if n_obj > 2 else now.new_zeros(qn, 0),
                       rel_now.flatten(1), rel_future.flatten(1)], -1)
        gates = (self.word_gate(self.question_encoder.learned_ids(input_ids)) * attention_mask.unsqueeze(-1).to(q.dtype)).sum(1)
        gamma, beta = (self.film(q) + gates).chunk(2, -1)
        h = self.head_in(x) * gamma + beta
        result = {"logits": self.head(h), "object_now": now, "object_future": future,
                  "object_features": pooled, "object_future_features": out}
        if self.path_delta is not None:  # (Q, T, n_obj, 2): positions after each action
            result["object_path"] = now[:, None] + self.path_delta(tokens[:, n_obj:]).view(qn, t, n_obj, 2)
        if return_attention:
            result["attention"] = attended[2].view(qn, n_obj, *keys.shape[2:])
        return result

    def _init_weights(self, module: nn.Module) -> None:
        # Keep PyTorch's default initialisation (random FiLM weights matter: a zero-initialised
        # FiLM layer gets no gradient through cancelling opposite questions).
        return
