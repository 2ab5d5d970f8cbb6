"""The embedded world model: tokenizer, grouped attention, save/load, and the opposite-questions case."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from swmctl.model.actions import ActionStats
from swmctl.model.embedded import EmbeddedSWM, EmbeddedSWMConfig
from swmctl.model.tokenizer import answer_ids, build_tokenizer, load_tokenizer
from swmctl.errors import SwmctlError


def test_tokenizer_is_built_locally_and_roundtrips(tmp_path):
    tok = build_tokenizer(["Is the {a} touching the {b}?", "Did the {a} stay still?"])
    ids = tok("Is the red moon touching the blue cube?").input_ids
    assert tok.unk_token_id not in ids  # colour and shape words come with every tokenizer
    assert tok("Is the zebra touching?").input_ids.count(tok.unk_token_id) == 1
    no, yes = answer_ids(tok)
    assert no != yes and tok.convert_ids_to_tokens([no, yes]) == ["no", "yes"]
    tok.save_pretrained(tmp_path)
    assert load_tokenizer(tmp_path)("did the red moon stay still").input_ids == tok("did the red moon stay still").input_ids
    with pytest.raises(SwmctlError):
        load_tokenizer(tmp_path / "missing")


def test_action_stats_normalise_to_unit_box_and_back(tmp_path):
    st = ActionStats.from_bounds(-0.03, 0.03, dim=2)
    a = torch.tensor([[-0.03, 0.0], [0.03, 0.015]])
    assert torch.allclose(st.normalize(a), torch.tensor([[-1.0, 0.0], [1.0, 0.5]]))
    assert torch.allclose(st.unnormalize(st.normalize(a)), a)
    st.save(tmp_path)
    assert ActionStats.load(tmp_path) == st
    with pytest.raises(SwmctlError):
        ActionStats.from_bounds(1.0, -1.0, dim=2)


def small_model(vocab=16, **kw):
    torch.manual_seed(0)
    return EmbeddedSWM(EmbeddedSWMConfig(vocab_size=vocab, d_model=32, conv_channels=32, head_hidden=64, **kw))


def test_grouped_attention_equals_per_query_attention():
    m = small_model()
    keys, values = torch.randn(3, 32, 5, 7), torch.randn(3, 32, 5, 7)
    queries = torch.randn(10, 3, 32)
    idx = torch.tensor([2, 0, 0, 1, 2, 2, 0, 1, 1, 2])
    pooled, coords = m._attend(keys, values, queries, idx)
    k, v = keys[idx].flatten(2), values[idx].flatten(2)
    w = (torch.einsum("qrd,qdn->qrn", queries, k) / np.sqrt(32)).softmax(-1)
    assert torch.allclose(pooled, torch.einsum("qrn,qdn->qrd", w, v), atol=1e-5)
    ys = torch.linspace(-1, 1, 5).view(5, 1).expand(5, 7).reshape(-1)
    assert torch.allclose(coords[..., 0], w @ ys, atol=1e-5)


def test_save_load_gives_identical_outputs_and_actions_get_gradients(tmp_path):
    m = small_model().eval()
    img = torch.rand(2, 3, 48, 80)
    ids = torch.randint(5, 16, (4, 9))
    acts = torch.randn(4, 6, 2, requires_grad=True)
    mask = torch.tensor([[1] * 6, [1] * 3 + [0] * 3, [0] * 6, [1] * 6], dtype=torch.bool)
    out = m(m.encode_image(img), torch.tensor([0, 0, 1, 1]), ids, ids != 0, acts, mask)["logits"]
    m.save_pretrained(tmp_path)
    m2 = EmbeddedSWM.from_pretrained(tmp_path).eval()
    out2 = m2(m2.encode_image(img), torch.tensor([0, 0, 1, 1]), ids, ids != 0, acts, mask)["logits"]
    assert torch.equal(out, out2)
    out[:, 1].sum().backward()
    g = acts.grad
    assert g[0].abs().sum() > 0 and g[1, :3].abs().sum() > 0
    assert torch.all(g[1, 3:] == 0) and torch.all(g[2] == 0)  # padded actions get no gradient


def squares(rng, n, h=48, w=80, s=6):
    imgs = np.full((n, 3, h, w), 0.2, np.float32)
    pos = rng.uniform([2, 2], [h - s - 2, w - s - 2], (n, 2, 2)).astype(int)
    for i, ((r1, c1), (r2, c2)) in enumerate(pos):
        imgs[i, :, r1:r1 + s, c1:c1 + s] = [[[1.0]], [[0.3]], [[0.3]]]
        imgs[i, :, r2:r2 + s, c2:c2 + s] = [[[0.3]], [[0.3]], [[1.0]]]
    centre = (pos + s / 2) / np.array([h, w]) * 2 - 1  # (row, col) in [-1, 1]
    return torch.from_numpy(imgs), pos, torch.from_numpy(centre.astype(np.float32))


def test_two_opposite_questions_about_one_image_learn_from_scratch():
    """'Is red left of blue?' and 'Is red right of blue?' on the same images (the case that
    stays at chance with late fusion). With the recipe's position supervision it must learn."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    m = small_model(vocab=16)
    left = torch.tensor([5, 6, 7, 9, 10, 12, 6, 8, 9])
    right = torch.tensor([5, 6, 7, 9, 11, 12, 6, 8, 9])
    opt = torch.optim.AdamW(m.parameters(), lr=2e-3)

    def run(imgs, pos):
        n = len(imgs)
        ids = torch.stack([left] * n + [right] * n)
        y = torch.from_numpy(np.concatenate([pos[:, 0, 1] < pos[:, 1, 1], pos[:, 0, 1] > pos[:, 1, 1]]).astype(int))
        out = m(m.encode_image(imgs), torch.arange(n).repeat(2), ids, ids != 0, torch.zeros(2 * n, 0, 2),
                torch.zeros(2 * n, 0, dtype=torch.bool))
        return out, y

    test_imgs, test_pos, _ = squares(np.random.default_rng(1), 128)
    for step in range(300):
        imgs, pos, centre = squares(rng, 32)
        out, y = run(imgs, pos)
        loss = F.cross_entropy(out["logits"], y) + F.mse_loss(out["object_now"][:, :2], centre.repeat(2, 1, 1))
        loss.backward()
        torch.nn.utils.clip_grad_norm_(m.parameters(), 1.0)
        opt.step()
        opt.zero_grad()
    with torch.no_grad():
        out, y = run(test_imgs, test_pos)
    acc = (out["logits"].argmax(-1) == y).float().mean().item()
    assert acc > 0.85, acc


def test_object_mentions_in_order_with_the_robot():
    from swmctl.model.mentions import ROBOT, object_mentions

    names = ["red moon", "red pentagon", "blue moon", "blue cube"]
    assert object_mentions("Is the red moon touching the blue cube?", names) == [0, 3]
    assert object_mentions("Is the blue cube touching the red moon?", names) == [3, 0]
    assert object_mentions("Is the robotic peg left of the blue moon?", names) == [ROBOT, 2]
    assert object_mentions("Is the blue cube in the robot's grip?", names) == [3, ROBOT]
    assert object_mentions("Does the robot have the red pentagon in its gripper?", names) == [ROBOT, 1]
    assert object_mentions("Is the red moonlight on?", names) == []
