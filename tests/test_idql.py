"""IDQL baseline: IQL losses, targets, selection, reward labels, persistence, training, CLI errors."""

import json

import numpy as np
import pytest
import torch
from test_policy_diffusion import TINY, synthetic_episode, write_store

from swmctl.envs.langtable.blocks import BLOCK_SETS
from swmctl.errors import SwmctlError
from swmctl.policies.commands import run_train_idql
from swmctl.policies.idql import (IDQLConfig, IDQLPolicy, expectile_loss, expectile_weights, polyak_update,
                                  select_best, td_target)
from swmctl.policies.idql_data import (build_transitions, chunk_labels, langtable_success_step, ogbench_success_step,
                                       world_episodes)
from swmctl.policies.idql_train import IDQLTrainConfig, critic_losses, train_idql
from swmctl.policies.config import PolicyConfig
from swmctl.policies.normalize import MinMaxNormalizer, PolicyNormalization
from swmctl.policies.proposer import IDQLProposer
from swmctl.policies.windows import load_policy_data

TASK = "reach_blue_cube"
NAMES = list(BLOCK_SETS["train"])
TINY_IDQL = {"batch_size": 8, "critic_batch_size": 8, "warmup_steps": 2, "eval_every": 4, "val_episodes": 1,
             "random_shift": 2, "critic_hidden": 16, "critic_layers": 1, "num_samples": 4, "lr": 3e-3,
             "critic_lr": 3e-3, "model": TINY}


def reach_episode(seed: int, steps: int, reach_at: int | None):
    """A synthetic episode whose peg is within 0.05 m of the blue cube from state ``reach_at`` on."""
    ep = synthetic_episode(seed, steps, task="play")
    block = np.zeros((steps + 1, 8, 2), np.float32) + 5.0  # every block far away ...
    if reach_at is not None:  # ... but the blue cube sits on the peg from reach_at on
        block[reach_at:, NAMES.index("blue_cube")] = ep.states["peg_xy"][reach_at:] + 0.01
    ep.states["block_xy"] = block
    ep.attrs["block_names"] = NAMES
    return ep


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("idql") / "lt"
    eps = [reach_episode(s, 10 + s % 3, reach_at=(5 + s % 4) if s % 2 == 0 else None) for s in range(10)]
    return write_store(root, eps)


def tiny_agent(seed: int = 0) -> IDQLPolicy:
    torch.manual_seed(seed)
    pc = PolicyConfig.from_dict({**PolicyConfig().to_dict(), **TINY, "horizon": 8, "task": TASK,
                                 "state_keys": ["peg_xy"], "state_dim": 2})
    norm = PolicyNormalization(MinMaxNormalizer((-0.03, -0.03), (0.03, 0.03)), MinMaxNormalizer((-0.5, -0.5), (0.5, 0.5)))
    return IDQLPolicy.build(IDQLConfig(pc, critic_hidden=16, critic_layers=1, num_samples=5), norm)


# --- IQL pieces -------------------------------------------------------------------------------------
def test_expectile_loss_on_known_numbers():
    diff = torch.tensor([1.0, -1.0])
    assert expectile_weights(diff, 0.7).tolist() == pytest.approx([0.7, 0.3])
    assert float(expectile_loss(diff, 0.7)) == pytest.approx(0.5)  # (0.7 * 1 + 0.3 * 1) / 2
    assert float(expectile_loss(torch.tensor([2.0, -1.0]), 0.9)) == pytest.approx((0.9 * 4 + 0.1 * 1) / 2)
    # expectile 0.5 is half the MSE: the value is the mean
    d = torch.tensor([0.3, -1.2, 2.0])
    assert float(expectile_loss(d, 0.5)) == pytest.approx(0.5 * float((d ** 2).mean()))


def test_td_target_and_v_target_use_the_min_of_the_two_target_qs():
    r, done, v = torch.tensor([0.0, 1.0]), torch.tensor([0.0, 1.0]), torch.tensor([2.0, 5.0])
    assert td_target(r, done, v, 0.99).tolist() == pytest.approx([1.98, 1.0])  # done: no bootstrap
    agent = tiny_agent()
    b = {"frame": torch.rand(3, 3, 45, 80), "state": torch.zeros(3, 2), "next_frame": torch.rand(3, 3, 45, 80),
         "next_state": torch.zeros(3, 2), "chunk": torch.zeros(3, 8, 2), "reward": torch.zeros(3), "done": torch.zeros(3)}
    with torch.no_grad():  # make head 1 of the target larger than head 0 by 1
        head = agent.q_target.heads[1][-1]
        head.bias.copy_(agent.q_target.heads[0][-1].bias + 1.0)
        head.weight.copy_(agent.q_target.heads[0][-1].weight)
        agent.q_target.heads[1][0].load_state_dict(agent.q_target.heads[0][0].state_dict())
        agent.q_target.heads[1][1].load_state_dict(agent.q_target.heads[0][1].state_dict())
        q_t = agent.q_target(b["frame"], b["state"], b["chunk"])
        v = agent.v(b["frame"], b["state"])
    torch.testing.assert_close(q_t[:, 1], q_t[:, 0] + 1.0)
    with torch.no_grad():
        v_loss, _ = critic_losses(agent, b, 0.99, 0.7)
    assert float(v_loss) == pytest.approx(float(expectile_loss(q_t[:, 0] - v, 0.7)), rel=1e-5)


def test_polyak_update_moves_the_target_by_tau():
    a, b = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    before = [p.clone() for p in a.parameters()]
    polyak_update(a, b, 0.005)
    for t0, t1, o in zip(before, a.parameters(), b.parameters()):
        torch.testing.assert_close(t1, t0 + 0.005 * (o - t0))


def test_select_best_returns_the_highest_q_chunk():
    chunks = torch.arange(4 * 8 * 2, dtype=torch.float32).view(4, 8, 2)
    best, i = select_best(chunks, torch.tensor([0.1, 0.9, -2.0, 0.5]))
    assert i == 1 and torch.equal(best, chunks[1])
    with pytest.raises(SwmctlError):
        select_best(chunks, torch.zeros(3))


def test_act_executes_the_argmax_of_the_target_critics_min_q():
    agent = tiny_agent()
    ep = reach_episode(0, 10, 5)
    best, q, chunks = agent.act(ep.rgb[:2], ep.states["peg_xy"][:2], generator=torch.Generator().manual_seed(0))
    assert chunks.shape == (5, 8, 2) and q.shape == (5,)
    np.testing.assert_array_equal(best, chunks[int(np.argmax(q))])
    q2 = agent.chunk_q(ep.rgb[1], ep.states["peg_xy"][:2], chunks).numpy()
    np.testing.assert_allclose(q, q2, rtol=1e-6)


# --- reward labels ----------------------------------------------------------------------------------
def test_reward_labels_of_an_episode_with_a_known_success_step():
    ep = reach_episode(3, 12, reach_at=7)
    k = langtable_success_step(TASK, ep.states, ep.attrs)
    assert k == 7
    assert langtable_success_step(TASK, reach_episode(4, 12, None).states, ep.attrs) == -1
    kept, r, done, nxt = chunk_labels(12, k, 4)
    assert kept.tolist() == [True] * 7 + [False] * 5  # the task is over from step 7 on
    assert r[kept].tolist() == [0, 0, 0, 1, 1, 1, 1]  # chunks t..t+4 that reach state 7
    assert done[kept].tolist() == r[kept].tolist()
    assert nxt.tolist() == [4] * 8 + [4, 3, 2, 1]
    kept, r, done, _ = chunk_labels(5, -1, 4)
    assert kept.all() and not r.any() and not done.any()


def test_ogbench_reward_labels_use_the_stored_success_step_or_recompute_stacking_from_states():
    """Cubes: red 0, blue 1, yellow 2, green 3. Blue rises onto yellow at step 3 while the gripper
    still holds it, and is released at step 5: the first success is 5 (stacked and released)."""
    T = 8
    pos = np.zeros((T, 4, 3))
    pos[:, :, 0] = np.arange(4) * 0.1
    pos[3:, 1] = pos[3:, 2] + [0.0, 0.0, 0.04]  # blue on yellow from step 3
    touching = np.zeros((T, 4, 4), bool)
    touching[3:, 1, 2] = touching[3:, 2, 1] = True
    gripper = np.zeros((T, 4), bool)
    gripper[:5, 1] = True  # holding blue until step 5
    states = {"cube_pos": pos, "cube_touching": touching, "gripper_touching": gripper}
    assert ogbench_success_step("stack_blue_yellow", states, {"task": "reach_red"}) == 5  # another task's episode
    assert ogbench_success_step("stack_blue_on_yellow_cube", states, {}) == 5  # a longer name of the same task
    assert ogbench_success_step("stack_yellow_blue", states, {}) == -1  # yellow never rises onto blue
    assert ogbench_success_step("reach_blue", states, {}) == 0  # touched from the start
    # an episode collected for this very task carries its env-judged step (the pads' own contacts)
    assert ogbench_success_step("stack_blue_yellow", states, {"task": "stack_blue_yellow", "success_step": 6}) == 6


def test_transitions_index_the_right_frames(store):
    world, keys, steps = world_episodes([str(store)], TASK)
    assert world == "langtable" and len(keys) == 10
    assert steps[:4] == [5, -1, 7, -1]
    data = load_policy_data(keys, (45, 80), ("peg_xy",), 2, 8)
    tr = build_transitions(data, steps, 8)
    # episode 0 (10 actions, success at 5): windows 0..4 kept, t=0 ends at frame 8, t=4 at 10 (the last)
    assert tr.window[:5].tolist() == [0, 1, 2, 3, 4]
    assert tr.frame[:5].tolist() == [0, 1, 2, 3, 4]
    assert tr.next_frame[:5].tolist() == [8, 9, 10, 10, 10]
    assert tr.reward[:5].tolist() == [1, 1, 1, 1, 1]
    # episode 1 (11 actions, never succeeds) starts at frame 11: every window kept, no reward
    e1 = tr.frame >= 11
    assert int((e1 & (tr.frame < 23)).sum()) == 11 and not tr.reward[e1 & (tr.frame < 23)].any()
    with pytest.raises(SwmctlError, match="labelled"):
        world_episodes([str(store)], "separate_green_star")


# --- persistence and training ---------------------------------------------------------------------
def test_save_load_gives_identical_outputs(tmp_path):
    agent = tiny_agent(seed=3)
    agent.save(tmp_path / "a", card={"note": "test"})
    back = IDQLPolicy.load(tmp_path / "a")
    ep = reach_episode(0, 10, 5)
    outs = [a.act(ep.rgb[:2], ep.states["peg_xy"][:2], generator=torch.Generator().manual_seed(7)) for a in (agent, back)]
    for x, y in zip(*outs):
        np.testing.assert_array_equal(x, y)
    assert "IDQL" in (tmp_path / "a" / "README.md").read_text()
    with pytest.raises(SwmctlError, match="not a swmctl IDQL"):
        IDQLPolicy.load(tmp_path)


def test_tiny_training_lowers_the_losses_and_resumes(store, tmp_path):
    logs = []
    cfg = IDQLTrainConfig.from_dict({**TINY_IDQL, "max_steps": 24, "eval_every": 12})
    s = train_idql([str(store)], TASK, tmp_path / "run", cfg, progress=False, on_log=logs.append)
    assert s["step"] == 24 and s["successes"] > 0
    first, last = logs[:4], logs[-4:]
    assert np.mean([r["loss"] for r in last]) < np.mean([r["loss"] for r in first])
    assert np.mean([r["q_loss"] for r in last]) < np.mean([r["q_loss"] for r in first])
    agent = IDQLPolicy.load(tmp_path / "run" / "last")
    assert agent.config.policy.horizon == 8 and agent.config.num_samples == 4
    # resuming to a larger budget continues from step 24
    s2 = train_idql([str(store)], TASK, tmp_path / "run", {**TINY_IDQL, "max_steps": 26}, progress=False)
    assert s2["step"] == 26
    prop = IDQLProposer(IDQLPolicy.load(tmp_path / "run" / "last"))
    ep = reach_episode(0, 10, 5)
    prop.reset()
    prop.observe(ep.rgb[0], {"peg_xy": ep.states["peg_xy"][0]})
    out = prop.propose(1, torch.Generator().manual_seed(0))
    assert out.shape == (1, 8, 2) and prop.last_q.shape == (4,)


def test_behaviour_policy_trains_the_base_policys_auxiliary_target(store, tmp_path):
    """aux_state_keys (the base recipe's block_xy head) reaches the behaviour policy, its loss is
    logged, and a resume with other keys is refused."""
    logs = []
    cfg = IDQLTrainConfig.from_dict({**TINY_IDQL, "max_steps": 8, "aux_state_keys": ["block_xy"]})
    train_idql([str(store)], TASK, tmp_path / "run", cfg, progress=False, on_log=logs.append)
    agent = IDQLPolicy.load(tmp_path / "run" / "last")
    assert tuple(agent.config.policy.aux_state_keys) == ("block_xy",) and agent.config.policy.aux_dim == 16
    records = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert all(r["aux_loss"] > 0 for r in records)
    with pytest.raises(SwmctlError, match="aux_state_keys"):
        train_idql([str(store)], TASK, tmp_path / "run", {**TINY_IDQL, "max_steps": 10}, progress=False)


def test_input_errors_are_one_line(store, tmp_path):
    cases = [
        (lambda: run_train_idql(None, TASK, tmp_path / "o"), "needs --data"),
        (lambda: run_train_idql([store], None, tmp_path / "o"), "needs --task"),
        (lambda: run_train_idql([tmp_path / "missing"], TASK, tmp_path / "o"), "no such collection folder"),
        (lambda: IDQLTrainConfig.from_dict({"expectile": 1.5}), "expectile"),
        (lambda: IDQLTrainConfig.from_dict({"num_samples": 0}), "num_samples"),
        (lambda: IDQLConfig.from_dict({"bogus": 1}), "unknown IDQL option"),
        (lambda: world_episodes([str(store)], "reach_purple_moon"), "can be labelled"),
    ]
    for fn, msg in cases:
        with pytest.raises(SwmctlError, match=msg) as e:
            fn()
        assert "\n" not in str(e.value)


def test_train_command_checks_its_budget_and_run_folder_and_holds_the_folders_lock(store, tmp_path):
    import yaml

    from swmctl.utils.lock import FolderLock

    for kwargs, msg in (({"seed": -3}, "--seed"), ({"max_minutes": -1.0}, "--max-minutes"),
                        ({"max_steps": 0}, "--max-steps")):
        with pytest.raises(SwmctlError, match=msg):
            run_train_idql([store], TASK, tmp_path / "o", **kwargs)
    policy_run = tmp_path / "policy"
    (policy_run / "last").mkdir(parents=True)
    (policy_run / "last" / "config.json").write_text(json.dumps({"format": "swmctl-diffusion-policy"}))
    with pytest.raises(SwmctlError, match="holds a policy run"):
        run_train_idql([store], TASK, policy_run)
    config = tmp_path / "idql.yaml"
    config.write_text(yaml.safe_dump({**TINY_IDQL, "max_steps": 2}))
    out = tmp_path / "run"
    assert run_train_idql([store], TASK, out, config, progress=False)["step"] == 2
    assert run_train_idql([store], TASK, out, config, max_steps=3, progress=False)["step"] == 3  # its own kind resumes
    with FolderLock(out), pytest.raises(SwmctlError, match="is in use by"):
        run_train_idql([store], TASK, out, config, max_steps=4, progress=False)  # a second trainer on one folder


def test_q_ranking_benchmark(store, tmp_path, capsys):
    import json
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import idql_q_ranking

    assert idql_q_ranking.rank_auc(np.array([3.0, 2.0]), np.array([1.0, 2.0])) == pytest.approx(0.875)
    assert idql_q_ranking.rank_auc(np.array([1.0]), np.array([])) is None
    tiny_agent().save(tmp_path / "agent")
    assert idql_q_ranking.main(["--idql", str(tmp_path / "agent"), "--data", str(store), "--chunks", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["episodes"]["successful"] + out["episodes"]["failed"] == 10 and out["chunk"] == 8
    if out["auc_first"] is not None:
        assert 0.0 <= out["auc_first"] <= 1.0
    assert idql_q_ranking.main(["--idql", str(tmp_path / "missing"), "--data", str(store)]) == 2
