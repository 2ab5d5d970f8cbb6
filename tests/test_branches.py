"""Counterfactual branches: collection (determinism, exact restore, resume), SAQA rows from
branches (labels from the stored states, grouping), ranking metrics and the ranking loss."""

import json
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from swmctl.data.collect import collect
from swmctl.data.saqa import SaqaDataset
from swmctl.data.saqa.generate import SaqaOptions, make_saqa
from swmctl.data.saqa.questions import FAMILIES
from swmctl.data.saqa.splits import make_rule
from swmctl.data.store import TrajectoryStore
from swmctl.envs import CollectConfig
from swmctl.envs.langtable.branches import KINDS, branch_plan
from swmctl.envs.langtable.world import LangTableWorld
from swmctl.model.metrics import evaluate_ranking, group_auc
from swmctl.model.swm import pairwise_rank_loss

WORLD = LangTableWorld()
PUSH = "push_red_moon_to_blue_cube"


def _cfg(**kw) -> CollectConfig:
    base = dict(env="langtable", policy="expert", task=PUSH, max_steps=20)
    base.update(kw)
    return WORLD.check_config(CollectConfig(**base))


@pytest.fixture(scope="module")
def trunk_pair():
    plain, _ = WORLD.collect_episode(_cfg(), 3)
    branched, timings = WORLD.collect_episode(_cfg(branches=6, branch_every=4, branch_horizon=8), 3)
    return plain, branched, timings


def test_the_trunk_is_bit_identical_with_and_without_branches(trunk_pair):
    plain, branched, _ = trunk_pair
    assert plain.branches is None
    assert np.array_equal(plain.rgb, branched.rgb) and np.array_equal(plain.actions, branched.actions)
    for k in plain.states:
        assert np.array_equal(plain.states[k], branched.states[k])


def test_branches_start_from_the_trunk_state_and_span_the_planned_kinds(trunk_pair):
    _, ep, timings = trunk_pair
    br = ep.branches
    points = np.arange(0, ep.num_steps, 4)
    assert list(np.unique(br.start)) == list(points)
    assert len(br) == 6 * len(points) and br.actions.shape[1:] == (8, 2)
    for k in ("peg_xy", "block_xy", "block_yaw"):
        assert np.array_equal(br.states[k][:, 0], ep.states[k][br.start])
    assert [br.kinds[i] for i in br.kind[br.start == 0]] == branch_plan(6, with_policy=False)
    assert np.all(np.abs(br.actions) <= 0.03 + 1e-7)
    assert timings.branch_states == len(br) * 8 and timings.branch > 0


def test_the_oracle_branch_replays_the_noiseless_expert_trunk(trunk_pair):
    """Restore really restores: the expert's own continuation in a branch is the trunk itself."""
    _, ep, _ = trunk_pair
    br = ep.branches
    oracle = np.flatnonzero(br.kind == KINDS.index("oracle"))
    checked = 0
    for b in oracle:
        s = int(br.start[b])
        n = min(8, ep.num_steps - s)
        if n <= 0:
            continue
        assert np.allclose(br.actions[b, :n], ep.actions[s:s + n], atol=1e-6)
        assert np.allclose(br.states["block_xy"][b, 1:n + 1], ep.states["block_xy"][s + 1:s + n + 1], atol=1e-4)
        checked += 1
    assert checked >= 2


def test_branches_are_deterministic_by_seed(trunk_pair):
    _, ep, _ = trunk_pair
    again, _ = WORLD.collect_episode(_cfg(branches=6, branch_every=4, branch_horizon=8), 3)
    other, _ = WORLD.collect_episode(_cfg(branches=6, branch_every=4, branch_horizon=8), 4)
    assert np.array_equal(ep.branches.actions, again.branches.actions)
    for k in ep.branches.states:
        assert np.array_equal(ep.branches.states[k], again.branches.states[k])
    assert not np.array_equal(ep.branches.actions[:6], other.branches.actions[:6])


def test_branch_kinds_choose_the_mix_and_push_away_pushes_the_named_block_from_its_partner():
    """--branch-kinds sets every point's kinds in order; push_away is the separate oracle on the
    trunk's own push pair, so the red moon ends farther from the blue cube than it started."""
    cfg = _cfg(max_steps=60, branches=3, branch_every=6, branch_horizon=16,
               branch_kinds=("oracle", "push_away", "push_away"))
    ep, _ = WORLD.collect_episode(cfg, 3)  # a short push: the peg is at the moon from the start
    br = ep.branches
    points = len(np.unique(br.start))
    assert points >= 2 and [br.kinds[k] for k in br.kind] == ["oracle", "push_away", "push_away"] * points
    names = ep.attrs["block_names"]
    a, b = names.index("red_moon"), names.index("blue_cube")
    d = np.linalg.norm(br.states["block_xy"][:, :, a] - br.states["block_xy"][:, :, b], axis=-1)  # (branch, t)
    moved = np.linalg.norm(br.states["block_xy"][:, -1, a] - br.states["block_xy"][:, 0, a], axis=-1)
    away = br.kind == br.kinds.index("push_away")
    assert np.all(d[away, -1] > d[away, 0] + 0.02) and np.all(moved[away] > 0.02)
    oracle = br.kind == br.kinds.index("oracle")
    assert np.all(d[oracle, -1] < d[oracle, 0] - 0.02)  # the expert from the same states brings them closer
    assert not np.array_equal(br.actions[1], br.actions[2])  # noisy: two push_away chunks of a point differ
    # the manifest of a default collection is unchanged by the new field (old collections resume)
    assert "branch_kinds" not in _cfg(branches=2).to_dict()
    assert CollectConfig.from_dict(cfg.to_dict()) == cfg


def test_push_experts_go_on_until_the_blocks_touch():
    ep, _ = WORLD.collect_episode(_cfg(max_steps=120), 0)
    names = ep.attrs["block_names"]
    xy = ep.states["block_xy"][-1]
    assert ep.attrs["success"]
    assert np.linalg.norm(xy[names.index("red_moon")] - xy[names.index("blue_cube")]) < 0.05


@pytest.fixture(scope="module")
def branch_saqa(tmp_path_factory):
    root = tmp_path_factory.mktemp("br")
    cfg = CollectConfig(env="langtable", policy="expert", task=PUSH, max_steps=16, branches=6, branch_every=8)
    collect(cfg, [0, 1, 2], root / "c")
    make_saqa([root / "c"], root / "s", SaqaOptions(horizons=2, max_horizon=8, seed=0), make_rule("2", None))
    return root


def test_branch_rows_are_answered_from_the_stored_branch_states(branch_saqa):
    ds = SaqaDataset(branch_saqa / "s", "all")
    store = TrajectoryStore(branch_saqa / "c")
    table = pq.read_table(branch_saqa / "s" / "saqa.parquet")
    rows = np.flatnonzero(ds.branch_ids >= 0)
    assert len(rows) > 100 and (ds.branch_ids < 0).sum() > 100
    rng = np.random.default_rng(0)
    for r in rng.choice(rows, 200, replace=False):
        row = ds[int(r)]
        br = store.branches(row.seed)
        assert br.start[row.branch] == row.start and br.kinds[br.kind[row.branch]] == row.branch_kind
        fam = FAMILIES[row.family]
        t = table.slice(int(r), 1).to_pylist()[0]  # the slot columns the reader does not load
        combos = fam.combos(8)
        c = np.flatnonzero((combos.a == t["obj_a"]) & (combos.b == t["obj_b"]) & (combos.x == t["slot_x"]))[0]
        states = {k: v[row.branch] for k, v in br.states.items()}
        pred, valid = fam.fn(states, np.array([0]), np.array([row.horizon]), combos)
        assert valid[0, c] and bool(pred[0, c]) ^ t["negated"] == row.answer
        _, actions, question, answer = ds.get_example(int(r))
        assert np.array_equal(actions, br.actions[row.branch, :row.horizon]) and question == row.question


def test_branch_rows_path_targets_follow_the_branch_states(branch_saqa):
    from swmctl.model.actions import ActionStats
    from swmctl.model.batching import GroupedBatcher
    from swmctl.model.tokenizer import build_tokenizer

    ds = SaqaDataset(branch_saqa / "s", "all")
    store = TrajectoryStore(branch_saqa / "c")
    batcher = GroupedBatcher(ds, build_tokenizer(ds.table["question"].to_pylist()),
                             ActionStats.from_bounds(-0.03, 0.03, dim=2), (90, 160), max_actions=16,
                             images=1, questions_per_image=1, seed=0)
    world = LangTableWorld()
    rows = np.flatnonzero(ds.branch_ids >= 0)
    for r in np.random.default_rng(1).choice(rows, 20, replace=False):
        row = ds[int(r)]
        br = store.branches(row.seed)
        ep = store.load(row.seed)
        pos = world.image_positions({k: v[row.branch] for k, v in br.states.items()}, ep.attrs)
        b = batcher.make_batch([np.array([r])])
        # branch state 0 is the trunk state at the branch point, so action s leads to branch state s
        assert np.allclose(pos[0], world.image_positions(ep.states, ep.attrs)[row.start], atol=1e-5)
        robot = b.target_path[0, :, -1]  # the robot is always the last target
        assert np.allclose(robot.numpy(), pos[1:row.horizon + 1, -1])


def test_graded_outcomes_follow_the_metric_branch_states(branch_saqa):
    """The graded outcome of a branch row orders rows like the metric quantity behind its family
    (distance change, final distance, displacement; sign flipped for negated questions), and is
    NaN on trunk rows and on families without one."""
    from swmctl.model.actions import ActionStats
    from swmctl.model.batching import GRADED_FAMILIES, GroupedBatcher
    from swmctl.model.tokenizer import build_tokenizer

    ds = SaqaDataset(branch_saqa / "s", "all")
    store = TrajectoryStore(branch_saqa / "c")
    table = pq.read_table(branch_saqa / "s" / "saqa.parquet", columns=["obj_a", "obj_b", "negated"]).to_pydict()
    batcher = GroupedBatcher(ds, build_tokenizer(ds.table["question"].to_pylist()),
                             ActionStats.from_bounds(-0.03, 0.03, dim=2), (90, 160), max_actions=16,
                             images=1, questions_per_image=1, seed=0)
    fams = np.array([ds.family_names[c] for c in ds.family_codes])
    graded_rows = np.flatnonzero((ds.branch_ids >= 0) & np.isin(fams, list(GRADED_FAMILIES)))
    got: dict[str, list[tuple[float, float]]] = {}
    for r in np.random.default_rng(2).choice(graded_rows, 150, replace=False):
        row = ds[int(r)]
        fam = fams[r]
        br = store.branches(row.seed)
        blocks, peg = br.states["block_xy"][row.branch], br.states["peg_xy"][row.branch]
        a, b = int(table["obj_a"][r]), int(table["obj_b"][r])
        pa = blocks[:, a]
        pb = peg if fam.startswith("peg_") else blocks[:, b]
        h = row.horizon
        kind = GRADED_FAMILIES[fam]
        metric = {"closer": np.linalg.norm(pa[0] - pb[0]) - np.linalg.norm(pa[h] - pb[h]),
                  "near": -np.linalg.norm(pa[h] - pb[h]), "moved": np.linalg.norm(pa[h] - pa[0])}[kind]
        g = float(batcher.make_batch([np.array([r])]).graded[0])
        got.setdefault(kind, []).append((-g if table["negated"][r] else g, float(metric)))
    assert set(got) == {"closer", "near", "moved"}
    for kind, pairs in got.items():
        g, m = np.array(pairs).T
        assert len(g) >= 10 and np.corrcoef(g, m)[0, 1] > 0.95, kind
    trunk = np.flatnonzero(ds.branch_ids < 0)[:5]
    other = np.flatnonzero((ds.branch_ids >= 0) & ~np.isin(fams, list(GRADED_FAMILIES)))[:5]
    for r in [*trunk, *other]:
        assert np.isnan(float(batcher.make_batch([np.array([r])]).graded[0]))


def test_graded_rank_loss_known_numbers():
    from swmctl.model.swm import graded_rank_loss

    logits = torch.tensor([[0.0, 1.0], [0.0, 0.5], [0.0, 2.0], [0.0, 0.0], [0.0, 3.0]])
    labels = torch.tensor([0, 0, 1, 0, 0])
    groups = torch.tensor([7, 7, 7, 7, -1])
    graded = torch.tensor([0.10, 0.05, 0.30, 0.09, 0.50])
    # same answer and outcome apart by > 0.02: (row 0 over row 1) and (row 3 over row 1); row 0 vs 3
    # differ by 0.01 only; row 2 answers yes (the other loss's pairs); row 4 is a trunk row
    want = (torch.nn.functional.softplus(torch.tensor(-0.5)) + torch.nn.functional.softplus(torch.tensor(0.5))) / 2
    assert torch.isclose(graded_rank_loss(logits, labels, groups, graded, 0.02), want)
    assert graded_rank_loss(logits, labels, groups, torch.full((5,), float("nan")), 0.02) == 0
    assert graded_rank_loss(logits, labels, groups, graded, 1.0) == 0  # no pair that far apart
    better = logits.clone()
    better[3, 1] = 1.0  # the row further towards yes now has the higher logit
    assert graded_rank_loss(better, labels, groups, graded, 0.02) < graded_rank_loss(logits, labels, groups, graded, 0.02)


def test_branch_rows_come_in_groups_of_one_start_and_question(branch_saqa):
    ds = SaqaDataset(branch_saqa / "s", "all")
    sel = np.flatnonzero(ds.groups >= 0)
    key = ds.seeds[sel].astype(np.int64) * 100_000 + ds.groups[sel]
    mixed = 0
    for k in np.unique(key):
        rows = sel[key == k]
        got = {(ds[int(r)].start, ds[int(r)].horizon, ds[int(r)].question) for r in rows}
        assert len(got) == 1 and len({int(ds.branch_ids[r]) for r in rows}) == len(rows) == 6
        mixed += len(set(ds.answers[rows].tolist())) == 2
    assert mixed / len(np.unique(key)) > 0.6  # questions whose answer depends on the chunk are preferred
    assert "branch_rows" in json.loads((branch_saqa / "s" / "meta.json").read_text())


def test_no_branches_option_gives_the_same_trunk_rows(branch_saqa, tmp_path):
    make_saqa([branch_saqa / "c"], tmp_path / "t", SaqaOptions(horizons=2, max_horizon=8, seed=0, branches=False),
              make_rule("2", None))
    a, b = SaqaDataset(branch_saqa / "s", "all"), SaqaDataset(tmp_path / "t", "all")
    trunk = a.branch_ids < 0
    assert (b.branch_ids < 0).all() and len(b) == trunk.sum()
    assert a.table.filter(trunk)["question"].to_pylist() == b.table["question"].to_pylist()


def test_group_auc_known_values():
    g = np.array([0, 0, 0, 1, 1])
    y = np.array([1, 0, 0, 1, 0], bool)
    assert group_auc(np.array([0.9, 0.1, 0.2, 0.3, 0.3]), y, g) == (0.75 * 0 + (2 + 0.5) / 3, 3)
    assert group_auc(y.astype(float), y, g)[0] == 1.0  # an oracle
    assert group_auc(np.full(5, 0.7), y, g)[0] == 0.5  # a model that ignores the actions
    assert group_auc(np.array([0.9, 0.1, 0.2, 0.3, 0.3]), y, g, mask=g == 0) == (1.0, 2)


def test_ranking_metrics_on_stub_models(branch_saqa):
    from swmctl.model.actions import ActionStats
    from swmctl.model.swm import SemanticWorldModel

    ds = SaqaDataset(branch_saqa / "s", "test")
    questions = [str(q) for q in set(SaqaDataset(branch_saqa / "s", "all").table["question"].to_pylist())]
    model = SemanticWorldModel.build(questions, ActionStats.from_bounds(-0.03, 0.03, dim=2), "langtable", (180, 320),
                                     image_size=(90, 160), d_model=32, conv_channels=32, head_hidden=64, max_actions=32)
    net = model.network
    with torch.no_grad():  # no path from the actions' values to the answer: ties inside every group
        net.action_projector.weight.zero_()
    rep = evaluate_ranking(model, ds, max_groups=200)
    assert rep is not None and rep.groups > 10
    assert all(v == pytest.approx(0.5) for v in rep.auc.values())
    assert rep.accuracy["all"] == pytest.approx(rep.shuffled_accuracy["all"])

    class Oracle(torch.nn.Module):  # answers from the labels that the batcher hands over
        def __init__(self, inner):
            super().__init__()
            self.inner, self.labels, self.config = inner, None, inner.config

        def encode_image(self, x):
            return self.inner.encode_image(x)

        def forward(self, *a):
            out = self.inner(*a)
            y = self.labels.float()
            out["logits"] = torch.stack([-(y * 2 - 1) * 5, (y * 2 - 1) * 5], -1)
            return out

    oracle = Oracle(net)
    model.network = oracle
    import swmctl.model.metrics as M

    make = M.GroupedBatcher.make_batch

    def make_and_remember(self, groups):
        b = make(self, groups)
        oracle.labels = b.labels
        return b

    M.GroupedBatcher.make_batch = make_and_remember
    try:
        rep = evaluate_ranking(model, ds, max_groups=200, shuffle=False)
    finally:
        M.GroupedBatcher.make_batch = make
    assert all(v == 1.0 for v in rep.auc.values())
    d = rep.to_dict()  # what --eval-only --json writes: the family means too
    assert d["mean_auc"] == 1.0 and (d["mean_auc_policy"] == 1.0 if rep.auc_policy else d["mean_auc_policy"] != d["mean_auc_policy"])


def test_pairwise_rank_loss_known_numbers():
    logits = torch.tensor([[0.0, 2.0], [0.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    labels = torch.tensor([1, 0, 1, 0])
    groups = torch.tensor([5, 5, -1, -1])  # only rows 0 and 1 form a pair
    want = torch.nn.functional.softplus(torch.tensor(-2.0))
    assert torch.isclose(pairwise_rank_loss(logits, labels, groups), want)
    assert pairwise_rank_loss(logits, labels, torch.full((4,), -1)) == 0
    # it falls when the yes-branch's logit rises above the no-branch's
    better = logits.clone()
    better[0, 1] = 4.0
    assert pairwise_rank_loss(better, labels, groups) < pairwise_rank_loss(logits, labels, groups)


def test_kill_9_mid_branching_resumes_to_the_same_collection(tmp_path):
    out, fresh = tmp_path / "k", tmp_path / "f"
    args = ["--env", "langtable", "--policy", "expert", "--task", PUSH, "--max-steps", "12", "--branches", "4",
            "--branch-every", "4", "--branch-horizon", "6", "--episodes-per-shard", "2"]
    cmd = [sys.executable, "-m", "swmctl", "collect", *args, "--seeds", "0-11", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    try:
        while time.time() < deadline and not list(out.glob("shard_*.hdf5")):
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    kept = len(json.loads((out / "manifest.json").read_text())["episodes"])
    assert kept < 12
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    collect(WORLD.check_config(CollectConfig(env="langtable", policy="expert", task=PUSH, max_steps=12, branches=4,
                                             branch_every=4, branch_horizon=6)), [0, 5, 11], fresh)
    a, b = TrajectoryStore(out), TrajectoryStore(fresh)
    assert a.seeds == list(range(12))
    for s in (0, 5, 11):
        ba, bb = a.branches(s), b.branches(s)
        assert np.array_equal(ba.actions, bb.actions) and np.array_equal(ba.states["block_xy"], bb.states["block_xy"])


@pytest.mark.parametrize("extra,msg", [
    (["--branches", "0"], "--branches must be >= 1"),
    (["--branches", "-3"], "--branches must be >= 1"),
    (["--branches", "4", "--branch-every", "0"], "--branch-every must be >= 1"),
    (["--branches", "4", "--branch-horizon", "0"], "--branch-horizon must be >= 1"),
    (["--policy", "diffusion"], "needs --policy-run"),
    (["--policy", "diffusion", "--policy-run", "/nonexistent/run"], "no such policy folder"),
    (["--policy", "random", "--policy-run", "/nonexistent/run"], "only applies to --policy diffusion"),
    (["--branches", "2", "--branch-kinds", "oracle,push_away,random"], "names 3 kinds for --branches 2"),
    (["--branches", "2", "--branch-kinds", "oracle,teleport"], "unknown branch kind 'teleport'"),
    (["--branches", "2", "--branch-kinds", "oracle*0,random"], "bad --branch-kinds entry"),
    (["--branches", "2", "--branch-kinds", "policy*2"], "needs --policy diffusion"),
    (["--branch-kinds", "oracle"], "--branch-kinds needs --branches"),
    (["--planner-base", "/nonexistent/run"], "--planner-base only applies to --policy planner"),
    (["--policy", "planner"], "--policy planner needs --policy-run"),
])
def test_bad_branch_options_are_one_line_errors(tmp_path, extra, msg):
    base = ["--env", "langtable", "--task", PUSH, "--seeds", "0", "--max-steps", "3", "--out", str(tmp_path / "o")]
    if "--policy" not in extra:
        base = ["--policy", "expert", *base]
    r = subprocess.run([sys.executable, "-m", "swmctl", "collect", *base, *extra], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and msg in lines[0] and "Traceback" not in r.stderr


@pytest.fixture(scope="module")
def tiny_base(tmp_path_factory):
    """A base policy of PUSH trained 4 steps on 4 short demonstrations (it proposes; nothing more)."""
    from swmctl.policies.train import train_policy

    root = tmp_path_factory.mktemp("tiny_base")
    tiny = {"image_size": [45, 80], "stem_patch": 2, "encoder_channels": [8, 16], "num_keypoints": 4,
            "obs_feature_dim": 16, "down_dims": [16, 32], "n_groups": 4, "step_embed_dim": 16, "kernel_size": 3}
    run = {"batch_size": 8, "noise_samples": 2, "lr": 3e-3, "warmup_steps": 2, "eval_every": 6, "val_episodes": 1,
           "model": tiny}
    collect(_cfg(max_steps=30), [3, 4, 7, 11], root / "demos")  # short successful pushes
    train_policy([root / "demos"], PUSH, root / "pol", run, max_steps=4, progress=False)
    return root / "pol"


def test_base_policy_rollouts_with_policy_branches(tiny_base, tmp_path):
    """--policy diffusion: a trained base policy drives the trunk; half the branches are its samples."""
    cfg = CollectConfig(env="langtable", policy="diffusion", task=PUSH, max_steps=8, branches=4, branch_horizon=16,
                        policy_run=str(tiny_base))
    rep = collect(cfg, [7, 8], tmp_path / "roll")
    again = collect(cfg, [7], tmp_path / "roll2")
    plain = collect(CollectConfig(env="langtable", policy="diffusion", task=PUSH, max_steps=8, policy_run=str(tiny_base)),
                    [7], tmp_path / "plain")
    assert rep.collected == 2 and rep.branches == 2 * 2 * 4 and again.collected == 1 and plain.collected == 1
    a, b = TrajectoryStore(tmp_path / "roll"), TrajectoryStore(tmp_path / "roll2")
    ea, eb = a.load(7), b.load(7)
    assert ea.attrs["policy"] == "diffusion" and ea.num_steps == 8
    assert np.array_equal(ea.actions, eb.actions) and np.array_equal(ea.branches.actions, eb.branches.actions)
    # the base's branch samples draw from their own stream: the trunk is the same without branches
    assert np.array_equal(ea.actions, TrajectoryStore(tmp_path / "plain").load(7).actions)
    kinds = [ea.branches.kinds[k] for k in ea.branches.kind]
    assert kinds.count("policy") == len(kinds) // 2
    assert np.all(np.abs(ea.branches.actions) <= 0.03 + 1e-7) and np.all(np.abs(ea.actions) <= 0.03 + 1e-7)


@pytest.fixture(scope="module")
def tiny_push_model(tmp_path_factory):
    """An untrained LangTable world model that knows PUSH's spec questions."""
    from swmctl.model.actions import ActionStats
    from swmctl.model.swm import SemanticWorldModel
    from swmctl.planning.spec import load_task_spec, spec_questions

    torch.manual_seed(0)
    qs = list(spec_questions(load_task_spec("langtable", PUSH)))
    m = SemanticWorldModel.build(qs, ActionStats.from_bounds(-0.03, 0.03, dim=2), "langtable", (180, 320),
                                 image_size=(45, 80), max_actions=16, d_model=16, conv_channels=16, head_hidden=16)
    path = tmp_path_factory.mktemp("lt_swm") / "tiny"
    m.save(path, {"note": "untrained, for tests"})
    return path


def test_a_planner_over_a_base_policy_drives_the_trunk(tiny_push_model, tiny_base, tmp_path):
    """--policy planner --planner-base: the eval's agent (gradient ascent from the best of 8 of the
    base's samples) drives the trunk, deterministic by seed and unchanged by branches, whose
    'policy' kinds are the base's samples."""
    from swmctl.data.collect import load_trunk_proposer, prepare_config
    from swmctl.planning.trunk import PlannerProposer

    def trunk(seed: int, **kw):  # noqa: ANN003, ANN202
        cfg = prepare_config(CollectConfig(env="langtable", policy="planner", task=PUSH, max_steps=8, noise_scale=0.0,
                                           policy_run=str(tiny_push_model), planner_base=str(tiny_base), **kw))
        return WORLD.collect_episode(cfg, seed, proposer=load_trunk_proposer(cfg))[0]

    plain, again = trunk(7), trunk(7)
    branched = trunk(7, branches=4, branch_every=4, branch_horizon=16)
    assert plain.attrs["policy"] == "planner" and plain.num_steps == 8
    assert np.array_equal(plain.actions, again.actions) and np.array_equal(plain.actions, branched.actions)
    assert not np.array_equal(plain.actions, trunk(8).actions)
    kinds = [branched.branches.kinds[k] for k in branched.branches.kind]
    assert kinds.count("policy") == len(kinds) // 2 == 4  # 2 points x 2 base samples
    assert np.all(np.abs(branched.branches.actions) <= 0.03 + 1e-7) and np.all(np.abs(plain.actions) <= 0.03 + 1e-7)
    agent = PlannerProposer(tiny_push_model, "langtable", PUSH, base_run=tiny_base)
    assert (agent.planner, agent.agent.proposals, agent.agent.objective) == ("gradient", 8, "prob")  # the eval's
    alone = PlannerProposer(tiny_push_model, "langtable", PUSH)
    assert alone.planner == "mppi" and alone.base is None
    # through the collector: both runs resolve to real paths in the manifest; without a base, no base key
    collect(prepare_config(CollectConfig(env="langtable", policy="planner", task=PUSH, max_steps=4,
                                         policy_run=str(tiny_push_model), planner_base=str(tiny_base))), [5], tmp_path / "c")
    manifest = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert Path(manifest["config"]["planner_base"]).is_absolute() and manifest["config"]["policy"] == "planner"
    assert "planner_base" not in CollectConfig(env="langtable", policy="expert", task=PUSH).to_dict()


def test_planner_trunk_inputs_are_one_line_errors(tiny_push_model, tiny_base, tmp_path):
    from swmctl.data.collect import prepare_config
    from swmctl.errors import SwmctlError

    model, base = str(tiny_push_model), str(tiny_base)
    cases = [
        (dict(policy="planner"), "--policy planner needs --policy-run"),
        (dict(policy="planner", policy_run=model, branches=2, branch_kinds=("policy", "random")),
         "branch kind 'policy' needs"),  # no base: nothing samples
        (dict(policy="planner", policy_run=str(tmp_path / "missing")), "no such model folder"),
        (dict(policy="planner", policy_run=model, planner_base=str(tmp_path / "missing")), "no such policy folder"),
        (dict(policy="planner", policy_run=base), "is not a swmctl world-model checkpoint"),  # swapped runs
        (dict(policy="planner", policy_run=model, planner_base=model), "policy"),
        (dict(policy="planner", policy_run=model, task=None), "needs --task"),
        (dict(policy="diffusion", policy_run=base, planner_base=base), "--planner-base only applies to --policy planner"),
        (dict(policy="expert", planner_base=base), "--planner-base only applies to --policy planner"),
    ]
    for kw, msg in cases:
        kw.setdefault("task", PUSH)
        with pytest.raises(SwmctlError, match=msg) as e:
            prepare_config(CollectConfig(env="langtable", max_steps=4, **kw))
        assert "\n" not in str(e.value)


def test_make_saqa_branch_options_on_the_command_line(branch_saqa, tmp_path):
    cmd = [sys.executable, "-m", "swmctl", "make-saqa", str(branch_saqa / "c"), "--horizons", "2", "--max-horizon", "8",
           "--test-seeds", "2", "--no-progress"]
    r = subprocess.run([*cmd, "--out", str(tmp_path / "nb"), "--no-branches"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (SaqaDataset(tmp_path / "nb", "all").branch_ids < 0).all()
    r = subprocess.run([*cmd, "--out", str(tmp_path / "one"), "--branch-horizons", "1"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    one = SaqaDataset(tmp_path / "one", "all")
    full = TrajectoryStore(branch_saqa / "c").branches(0).horizon
    assert set(one.horizons[one.branch_ids >= 0].tolist()) == {full}  # only the full chunk
    r = subprocess.run([*cmd, "--out", str(tmp_path / "bad"), "--branch-horizons", "0"], capture_output=True, text=True,
                       timeout=300)
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "--branch-horizons must be >= 1" in lines[0]
