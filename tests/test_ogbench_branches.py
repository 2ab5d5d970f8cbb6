"""Counterfactual branches of the OGBench cube world: exact restore, determinism, labels, CLI errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ogbench")

from swmctl.envs import CollectConfig, get_world  # noqa: E402
from swmctl.envs.ogbench_cube.branches import KINDS, NOISE_SCALES, branch_plan  # noqa: E402
from swmctl.envs.ogbench_cube.world import simulate  # noqa: E402

WORLD = get_world("ogbench")
REPO = Path(__file__).resolve().parents[1]
STEPS, K, EVERY, H = 20, 9, 6, 6  # 4 branch points x 9 branches (every kind) x 6 actions


def _cfg(**kw) -> CollectConfig:  # noqa: ANN003
    kw.setdefault("max_steps", STEPS)
    kw.setdefault("task", "stack_blue_yellow")
    return WORLD.check_config(CollectConfig(env="ogbench", **kw))


def _branched(**kw) -> CollectConfig:  # noqa: ANN003
    return _cfg(branches=K, branch_every=EVERY, branch_horizon=H, **kw)


@pytest.fixture(scope="module")
def expert():  # noqa: ANN201
    """(trunk without branches, trunk with branches) of a noiseless expert."""
    return simulate(_cfg(policy="expert"), 3), simulate(_branched(policy="expert"), 3)


def _kind(br, name: str) -> np.ndarray:  # noqa: ANN001
    return np.flatnonzero(br.kind == KINDS.index(name))


def test_every_kind_in_the_first_nine() -> None:
    # every kind but "policy" (base-policy samples, only where a proposer is given)
    assert set(branch_plan(K)) == set(KINDS) - {"policy"} and branch_plan(K)[0] == "oracle"
    assert branch_plan(2) == ["oracle", "oracle_noise"]


def test_layout(expert) -> None:  # noqa: ANN001
    plain, sim = expert
    br = sim.branches
    assert br.kinds == KINDS and len(br) == K * 4 and br.horizon == H
    assert list(br.start) == [s for s in (0, 6, 12, 18) for _ in range(K)]
    assert br.actions.shape == (K * 4, H, 5) and np.abs(br.actions).max() <= 1.0
    assert set(br.states) == set(plain.states)
    for k, v in br.states.items():
        assert v.shape == (K * 4, H + 1, *plain.states[k].shape[1:]) and v.dtype == plain.states[k].dtype, k
    assert sim.branch_states == K * 4 * H and sim.branch_seconds > 0


@pytest.mark.parametrize("policy", ["expert", "noisy", "play"])
def test_trunk_identical_with_and_without_branches(policy: str, expert) -> None:  # noqa: ANN001
    # noisy and play draw from the global np.random every step: the branches must restore it.
    if policy == "expert":
        a, b = expert
    else:
        a, b = simulate(_cfg(policy=policy, max_steps=14), 4), simulate(_branched(policy=policy, max_steps=14), 4)
    assert b.branches is not None and len(b.branches) == K * len(range(0, len(a.actions), EVERY))
    assert np.array_equal(a.actions, b.actions)
    for k in a.states:
        assert np.array_equal(a.states[k], b.states[k]), k
    assert np.array_equal(a.success, b.success)


def test_same_seed_same_branches(expert) -> None:  # noqa: ANN001
    _, first = expert
    again = simulate(_branched(policy="expert"), 3).branches
    br = first.branches
    assert np.array_equal(br.start, again.start) and np.array_equal(br.kind, again.kind)
    assert np.array_equal(br.actions, again.actions)
    for k in br.states:
        assert np.array_equal(br.states[k], again.states[k]), k
    other = simulate(_branched(policy="expert"), 4).branches
    assert not np.array_equal(br.states["qpos"][:, 0], other.states["qpos"][:, 0])


def test_branch_state_zero_is_the_trunk_state(expert) -> None:  # noqa: ANN001
    _, sim = expert
    br = sim.branches
    for k in br.states:
        assert np.array_equal(br.states[k][:, 0], sim.states[k][br.start]), k
    # ... and every branch moves away from it
    assert (np.abs(br.states["qpos"][:, -1] - br.states["qpos"][:, 0]).max(1) > 1e-4).all()


def test_oracle_branch_follows_the_expert_trunk(expert) -> None:  # noqa: ANN001
    _, sim = expert
    br = sim.branches
    full = [b for b in _kind(br, "oracle") if br.start[b] + H <= STEPS]
    assert len(full) == 3  # starts 0, 6, 12 lie wholly inside the trunk
    for b in full:
        s = br.start[b]
        assert np.array_equal(br.actions[b], sim.actions[s: s + H])
        for k in br.states:
            assert np.array_equal(br.states[k][b], sim.states[k][s: s + H + 1]), (k, s)
    # The variants are not the oracle: noise, rotation in xy, gripper flip (of the same point's chunk).
    for b in _kind(br, "oracle_noise"):
        assert not np.array_equal(br.actions[b], br.actions[_kind(br, "oracle")[b // K]])
    for b in _kind(br, "oracle_flipped"):
        ref = br.actions[_kind(br, "oracle")[b // K]]
        assert np.array_equal(br.actions[b][:, 4], -ref[:, 4]) and np.array_equal(br.actions[b][:, :4], ref[:, :4])
    for b in _kind(br, "oracle_rotated"):
        ref = br.actions[_kind(br, "oracle")[b // K]]
        assert np.allclose(br.actions[b][:, 2:], ref[:, 2:])
        assert not np.allclose(br.actions[b][:, :2], ref[:, :2])
    # Two noise branches per point, at NOISE_SCALES[0] then [1]: the larger scale moves the
    # first action (the same oracle action plus noise) further from the oracle's.
    noisy = _kind(br, "oracle_noise").reshape(4, 2)
    first = np.abs(br.actions[noisy][:, :, 0] - br.actions[_kind(br, "oracle")][:, None, 0]).mean(axis=(0, 2))
    assert NOISE_SCALES[1] > NOISE_SCALES[0] and first[1] > 1.5 * first[0] > 0


def test_other_subgoals_avoid_the_trunk_task() -> None:
    from swmctl.envs.ogbench_cube.branches import BranchRoller
    from swmctl.envs.ogbench_cube.oracles import ExpertPolicy, GraspPolicy
    from swmctl.envs.ogbench_cube.tasks import parse_task
    from swmctl.envs.ogbench_cube.world import _contact_model, _sim_env

    env = _sim_env()
    ob, info = env.reset(seed=1)
    task = parse_task("stack_blue_yellow")
    roller = BranchRoller(env, 3, 4, task, _contact_model(env))
    rng = np.random.default_rng(0)
    stacks = {(o.task.cube, o.task.base) for o in (roller._other_oracle("other_stack", ob, info, rng) for _ in range(60))}
    grasps = {o.cube for o in (roller._other_oracle("other_grasp", ob, info, rng) for _ in range(30))}
    reaches = {o.task.cube for o in (roller._other_oracle("other_reach", ob, info, rng) for _ in range(30))}
    assert (1, 2) not in stacks and len(stacks) == 11
    assert grasps == reaches == {0, 2, 3}
    g = roller._other_oracle("other_grasp", ob, info, rng)
    assert isinstance(g, GraspPolicy) and isinstance(roller._other_oracle("other_reach", ob, info, rng), ExpertPolicy)
    assert np.allclose(g.target, info[f"privileged/block_{g.cube}_pos"] + (0, 0, GraspPolicy.LIFT))


def test_policy_branches_replay_the_proposers_chunks() -> None:
    from swmctl.envs.ogbench_cube.branches import BranchRoller
    from swmctl.envs.ogbench_cube.oracles import ExpertPolicy
    from swmctl.envs.ogbench_cube.tasks import parse_task
    from swmctl.envs.ogbench_cube.world import _contact_model, _sim_env

    env = _sim_env()
    ob, info = env.reset(seed=1)
    task = parse_task("stack_blue_yellow")
    chunks = np.linspace(-1.5, 1.5, 2 * 4 * 5).reshape(2, 4, 5)  # longer than the horizon, partly out of bounds
    roller = BranchRoller(env, 2, 3, task, _contact_model(env), kinds=["policy", "random"],
                          propose=lambda n: chunks[:n])
    actions, states = roller.roll(0, ExpertPolicy(task), ob, info, np.random.default_rng(0))
    assert np.array_equal(actions[0], np.clip(chunks[0, :3], -1.0, 1.0)) and len(states) == 2
    assert list(roller.branch_set().kind) == [KINDS.index("policy"), KINDS.index("random")]
    with pytest.raises(ValueError, match="need a proposer"):
        BranchRoller(env, 1, 3, task, _contact_model(env), kinds=["policy"])


def test_stored_branch_labels_match_their_qpos(tmp_path) -> None:  # noqa: ANN001
    import h5py

    from swmctl.data.store import read_episode_group, write_episode_file
    from swmctl.envs.ogbench_cube.predicates import compute_states
    from swmctl.envs.ogbench_cube.world import _sim_env

    # Long chunks from a short trunk: the grippers get down to the cubes (contact facts to check).
    cfg = _cfg(policy="noisy", max_steps=4, branches=K, branch_every=2, branch_horizon=20)
    ep, tm = WORLD.collect_episode(cfg, 7)
    assert tm.branch_states == 2 * K * 20 and tm.branch > 0 and len(ep.branches) == 2 * K
    write_episode_file(tmp_path / "ep.hdf5", ep)
    with h5py.File(tmp_path / "ep.hdf5", "r") as f:
        br = read_episode_group(f["data/demo_0"]).branches
    assert br.kinds == KINDS and np.array_equal(br.actions, ep.branches.actions)
    n = len(br) * (br.horizon + 1)
    again, _ = compute_states(_sim_env()._model, br.states["qpos"].reshape(n, -1), br.states["qvel"].reshape(n, -1))
    for k in br.states:
        assert np.array_equal(again[k].reshape(br.states[k].shape), br.states[k]), k
    assert br.states["gripper_touching"].any()  # the test is not vacuous


@pytest.mark.parametrize("args, msg", [
    (["--branches", "0"], "--branches must be >= 1"),
    (["--branches", "3", "--branch-every", "0"], "--branch-every must be >= 1"),
    (["--branches", "3", "--branch-horizon", "-2"], "--branch-horizon must be >= 1"),
    (["--policy", "diffusion"], "needs --policy-run"),
    (["--policy", "expert", "--policy-run", "/nonexistent/run"], "only applies to --policy diffusion"),
    (["--policy", "diffusion", "--policy-run", "/nonexistent/run"], "no such policy folder"),
    (["--policy", "diffusion", "--policy-run", "/nonexistent/run", "--random-prob", "0.1"], "--random-prob"),
    (["--branches", "2", "--branch-kinds", "policy*2"], "needs --policy diffusion"),
])
def test_bad_branch_options_are_one_line_exit_2(tmp_path, args: list[str], msg: str) -> None:  # noqa: ANN001
    out = tmp_path / "c"
    r = subprocess.run([sys.executable, "-m", "swmctl", "collect", "--env", "ogbench", "--task", "stack_blue_yellow",
                        "--seeds", "0", "--max-steps", "3", "--out", str(out), *args],
                       capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and msg in lines[0], r.stderr
    assert not out.exists()


class PixelProposer:
    """A stand-in base policy: its chunks depend on the pixels of the last frame it observed and
    on its generator, and it records every frame it was shown."""

    def reset(self) -> None:
        self.frames: list[np.ndarray] = []
        self.proposed: list[np.ndarray] = []

    def observe(self, frame, info) -> None:  # noqa: ANN001
        assert frame is not None and frame.dtype == np.uint8
        self.frames.append(frame.copy())

    def propose(self, n: int, generator) -> np.ndarray:  # noqa: ANN001
        import torch

        m = float(self.frames[-1][::5, ::5].mean())
        k = np.arange(16 * 5, dtype=np.float64).reshape(16, 5)
        noise = torch.rand((n, 16, 5), generator=generator).numpy()
        out = (np.sin(k * 0.37 + m * 3.1)[None] * 0.9 + 0.6 * (noise - 0.5)).astype(np.float32)
        self.proposed.append(out)
        return out


def _policy_trunk(seed: int, **kw):  # noqa: ANN003, ANN202
    cfg = _cfg(policy="diffusion", policy_run="stub", max_steps=12, **kw)
    prop = PixelProposer()
    ep, timings = WORLD.collect_episode(cfg, seed, proposer=prop)
    return ep, timings, prop


def test_a_base_policy_drives_the_trunk_on_the_evaluation_envs_frames() -> None:
    from swmctl.envs.ogbench_cube.gym_env import CubeWorldEnv

    plain, _, prop = _policy_trunk(5, noise_scale=0.0)
    branched, tm, _ = _policy_trunk(5, noise_scale=0.0, branches=4, branch_every=6, branch_horizon=5)
    again, _, _ = _policy_trunk(5, noise_scale=0.0, branches=4, branch_every=6, branch_horizon=5)
    assert plain.attrs["policy"] == "diffusion" and plain.num_steps == 12 and plain.rgb.shape[0] == 13
    # the frames the policy read are the stored ones, rendered as a closed-loop evaluation renders them
    assert np.array_equal(np.stack(prop.frames), plain.rgb)
    env = CubeWorldEnv(task="stack_blue_yellow")
    first, _ = env.reset(seed=5)
    assert np.array_equal(first, plain.rgb[0])
    # without noise the trunk executes the first 4 actions of each proposal
    chunks = np.concatenate([p[0, :4] for p in prop.proposed[:3]])
    assert np.allclose(plain.actions, np.clip(chunks, -1, 1), atol=1e-6)
    # branches draw from their own streams: the trunk is the same with them, and by seed
    assert np.array_equal(plain.actions, branched.actions) and np.array_equal(plain.rgb, branched.rgb)
    assert np.array_equal(branched.branches.actions, again.branches.actions)
    br = branched.branches
    kinds = [br.kinds[k] for k in br.kind]
    assert kinds == (["policy"] * 2 + branch_plan(2)) * 2 and tm.branch_states == 2 * 4 * 5
    for i in np.flatnonzero(br.start >= 0):  # every branch starts from the trunk's state at its point
        t = int(br.start[i])
        assert np.array_equal(br.states["qpos"][i, 0], plain.states["qpos"][t])
    noisy, _, _ = _policy_trunk(5, noise_scale=0.1)
    assert not np.allclose(noisy.actions, plain.actions) and np.all(np.abs(noisy.actions) <= 1.0)


def test_graded_outcomes_are_the_cubes_metric_quantities(tmp_path) -> None:  # noqa: ANN001
    """OGBench's graded ranking outcomes come from the branch states in metres: the named pair's
    3-D distance change / final distance, the top cube's offset from resting on the bottom one,
    the cube and the pinch site for the gripper families; sign flipped for negated questions, NaN
    on trunk rows and for "cube grasped"."""
    import pyarrow.parquet as pq

    from swmctl.data.collect import collect
    from swmctl.data.saqa import SaqaDataset
    from swmctl.data.saqa.families_ogbench import FAMILIES as OG_FAMILIES
    from swmctl.data.saqa.generate import SaqaOptions, make_saqa
    from swmctl.data.saqa.splits import make_rule
    from swmctl.data.store import TrajectoryStore
    from swmctl.model.actions import ActionStats
    from swmctl.model.batching import GRADED_FAMILIES, ROBOT_PAIR_FAMILIES, GroupedBatcher
    from swmctl.model.tokenizer import build_tokenizer

    graded = {f.name for f in OG_FAMILIES} - {"cube_grasped"}  # a grasp is not a matter of distance
    assert graded <= set(GRADED_FAMILIES) and "cube_grasped" not in GRADED_FAMILIES
    cfg = _cfg(policy="noisy", max_steps=16, branches=K, branch_every=8, branch_horizon=12)
    collect(cfg, [7], tmp_path / "c")
    make_saqa([tmp_path / "c"], tmp_path / "s", SaqaOptions(horizons=2, max_horizon=12, seed=0, mixed_only_prob=1.0),
              make_rule("7", None))
    ds = SaqaDataset(tmp_path / "s", "all")
    store = TrajectoryStore(tmp_path / "c")
    table = pq.read_table(tmp_path / "s" / "saqa.parquet", columns=["obj_a", "obj_b", "negated"]).to_pydict()
    batcher = GroupedBatcher(ds, build_tokenizer(ds.table["question"].to_pylist()),
                             ActionStats.from_bounds(-1.0, 1.0, dim=5), (56, 56), max_actions=12,
                             images=1, questions_per_image=1, seed=0)
    fams = np.array([ds.family_names[c] for c in ds.family_codes])
    br = store.branches(7)
    rng = np.random.default_rng(3)
    picks = [rng.choice(rows, min(len(rows), 30), replace=False) for f in OG_FAMILIES
             if len(rows := np.flatnonzero((ds.branch_ids >= 0) & (fams == f.name)))]
    seen: set[str] = set()
    for r in np.concatenate(picks):
        row, fam = ds[int(r)], fams[r]
        cubes, grip = br.states["cube_pos"][row.branch], br.states["gripper_pos"][row.branch]
        h, a = row.horizon, int(table["obj_a"][r])
        pa = cubes[:, a]
        pb = grip if fam in ROBOT_PAIR_FAMILIES else cubes[:, int(table["obj_b"][r])]
        got = float(batcher.make_batch([np.array([r])]).graded[0])
        if fam not in graded:
            assert np.isnan(got), fam
            continue
        want = {"closer": np.linalg.norm(pa[0] - pb[0]) - np.linalg.norm(pa[h] - pb[h]),
                "near": -np.linalg.norm(pa[h] - pb[h]),
                "on_top": -(np.linalg.norm(pa[h, :2] - pb[h, :2]) + abs(pa[h, 2] - pb[h, 2] - 0.04))}[
            GRADED_FAMILIES[fam]]
        assert np.isclose(-got if table["negated"][r] else got, want, atol=1e-5), (fam, row)
        seen.add(fam)
    assert seen == graded
    for r in np.flatnonzero(ds.branch_ids < 0)[:5]:
        assert np.isnan(float(batcher.make_batch([np.array([r])]).graded[0]))


@pytest.fixture(scope="module")
def tiny_reach_model(tmp_path_factory):  # noqa: ANN001, ANN201
    """An untrained OGBench world model that knows the reach spec's questions."""
    import torch

    from swmctl.model.actions import ActionStats
    from swmctl.model.swm import SemanticWorldModel
    from swmctl.planning.spec import load_task_spec, spec_questions

    torch.manual_seed(0)
    m = SemanticWorldModel.build(list(spec_questions(load_task_spec("ogbench", "reach_red"))),
                                 ActionStats.from_bounds(-1, 1, dim=5), "ogbench", (224, 224), image_size=(56, 56),
                                 max_actions=16, d_model=16, conv_channels=16, head_hidden=16)
    path = tmp_path_factory.mktemp("og_swm") / "tiny"
    m.save(path, {"note": "untrained, for tests"})
    return path


def _planner_trunk(model, seed: int, **kw):  # noqa: ANN001, ANN003, ANN202
    from swmctl.data.collect import load_trunk_proposer

    cfg = _cfg(policy="planner", policy_run=str(model), task="reach_red", max_steps=8, **kw)
    return WORLD.collect_episode(cfg, seed, proposer=load_trunk_proposer(cfg))[0]


def test_a_world_models_planner_drives_the_trunk(tiny_reach_model, tmp_path) -> None:  # noqa: ANN001
    from swmctl.data.collect import collect, prepare_config

    plain = _planner_trunk(tiny_reach_model, 5, noise_scale=0.0)
    again = _planner_trunk(tiny_reach_model, 5, noise_scale=0.0)
    branched = _planner_trunk(tiny_reach_model, 5, noise_scale=0.0, branches=2, branch_every=4, branch_horizon=4)
    other = _planner_trunk(tiny_reach_model, 6, noise_scale=0.0)
    assert plain.attrs["policy"] == "planner" and plain.num_steps == 8 and plain.rgb.shape[0] == 9
    # the plans draw from the seed's stream: the same seed gives the same trunk, with or without branches
    assert np.array_equal(plain.actions, again.actions) and np.array_equal(plain.actions, branched.actions)
    assert not np.array_equal(plain.actions[:4], other.actions[:4])
    assert np.abs(plain.actions).max() <= 1.0 and np.abs(plain.actions).max() > 0
    br = branched.branches
    assert [br.kinds[k] for k in br.kind] == branch_plan(2) * 2  # the world's mix: no samples to branch on
    # through the collector: the run resolves to its real path, and the trunk is what the manifest says
    collect(prepare_config(_cfg(policy="planner", policy_run=str(tiny_reach_model), task="reach_red", max_steps=4,
                                noise_scale=0.0)), [5], tmp_path / "c")
    import json

    manifest = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert manifest["config"]["policy"] == "planner" and Path(manifest["config"]["policy_run"]).is_absolute()


def test_planner_trunk_inputs_are_one_line_errors(tiny_reach_model, tmp_path) -> None:  # noqa: ANN001
    from swmctl.data.collect import prepare_config
    from swmctl.errors import SwmctlError

    cases = [
        (dict(policy="planner", task="reach_red"), "--policy planner needs --policy-run"),
        (dict(policy="planner", task="reach_red", policy_run=str(tiny_reach_model), branches=2, branch_every=4,
              branch_kinds=("policy", "random")), "branch kind 'policy' needs"),
        (dict(policy="planner", task="reach_red", policy_run=str(tmp_path / "missing")), "no such model folder"),
        (dict(policy="planner", policy_run=str(tiny_reach_model)), "needs --task"),
        (dict(policy="expert", task="reach_red", policy_run=str(tiny_reach_model)), "only applies to --policy"),
    ]
    for kw, msg in cases:
        kw.setdefault("max_steps", 4)
        with pytest.raises(SwmctlError, match=msg) as e:
            prepare_config(CollectConfig(env="ogbench", **kw))
        assert "\n" not in str(e.value)


class StubPlannerOverBase:
    """A stand-in planner trunk over a base (``PlannerProposer`` with ``--planner-base``): it plans
    by taking the first of its base's samples; the base's samples are its ``base``."""

    def __init__(self) -> None:
        self.base = PixelProposer()

    def reset(self) -> None:
        self.base.reset()

    def observe(self, frame, info) -> None:  # noqa: ANN001
        self.base.observe(frame, info)

    def propose(self, n: int, generator) -> np.ndarray:  # noqa: ANN001
        assert n == 1
        return self.base.propose(4, generator)[:1]


def test_a_planner_over_a_base_takes_policy_branches_from_the_base() -> None:
    def trunk(**kw):  # noqa: ANN003, ANN202
        cfg = _cfg(policy="planner", policy_run="stub", planner_base="stub", max_steps=12, noise_scale=0.0, **kw)
        return WORLD.collect_episode(cfg, 5, proposer=StubPlannerOverBase())[0]

    plain, branched = trunk(), trunk(branches=4, branch_every=6, branch_horizon=5)
    assert plain.attrs["policy"] == "planner"
    assert np.array_equal(plain.actions, branched.actions)  # the base's branch samples use their own stream
    br = branched.branches
    assert [br.kinds[k] for k in br.kind] == (["policy"] * 2 + branch_plan(2)) * 2
    # without a base, a planner's default mix has no policy kind
    bare = WORLD.collect_episode(_cfg(policy="planner", policy_run="stub", max_steps=6, noise_scale=0.0, branches=4,
                                      branch_every=6, branch_horizon=5), 5, proposer=StubPlannerOverBase())[0]
    assert "policy" not in [bare.branches.kinds[k] for k in bare.branches.kind]
