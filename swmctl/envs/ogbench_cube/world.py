"""The OGBench cube world for ``swmctl collect --env ogbench``.

Episodes are simulated in OGBench's state env (~2-4 ms per 10 Hz action, policy included), their
``qpos``/``qvel`` saved, privileged labels computed from each saved state after ``mj_forward``,
and frames rendered afterwards by replaying the states in a cached visual env (see
:mod:`render`). Everything is a function of the seed: ``reset(seed=seed)`` seeds the env's RNG
and ``np.random.seed(seed)`` seeds the global RNG that OGBench's oracles draw from.

With ``cfg.branches``, every ``cfg.branch_every`` trunk steps ``cfg.branches`` alternative chunks
of ``cfg.branch_horizon`` 10 Hz actions are rolled out (physics only) from the trunk state and
stored as ``Episode.branches`` (see :mod:`branches`).

Policies: expert, noisy, play, random, ``mix`` (the paper's suboptimal data: even seeds run
the noisy expert, odd seeds run play; ``attrs["sub_policy"]`` says which), and ``diffusion``: a
trained base policy (``cfg.policy_run``) drives the trunk as in a closed-loop evaluation (the
frames it reads are rendered as :class:`~swmctl.envs.ogbench_cube.gym_env.CubeWorldEnv` renders
them, a proposal every ``POLICY_EXECUTE`` actions, Gaussian noise ``cfg.noise_scale`` on each
executed action), so that the states and chunks a planner scores are in the data; half of each
point's branches are then the base's own samples. ``planner``: the same, with the planning agent of
a world model (``cfg.policy_run`` names its run, :mod:`swmctl.planning.trunk`) proposing, so that
the states where the planner fails become the next model's branch points: MPPI, or with
``cfg.planner_base`` the best of that base's samples, which are then half the branches.

``cfg.extra``: ``{"render": "replay"}`` (default: replay with shadows off, the arm links hidden
and no MSAA), ``"replay_full"`` (replay with OGBench's default visuals) or ``"inline"`` (OGBench's
visual env, rendering while it steps: the slow baseline of the benchmark); ``{"floor": "random"}``
(``--random-floor``): each episode's frames on a floor of its own colour (:mod:`floor`). A base
policy driving the trunk still reads frames on the default floor, the one it was trained on; the
stored frames are rendered again on the episode's floor.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from swmctl.data.episode import BranchSet, Episode
from swmctl.envs.base import PROPOSED_POLICIES as PROPOSED, CollectConfig, EpisodeTimings, policy_sampler
from swmctl.envs.ogbench_cube.env import (
    CAMERA,
    CONTROL_TIMESTEP,
    ENV_ID,
    IMAGE_SIZE,
    PHYSICS_TIMESTEP,
    make_cube_env,
)
from swmctl.envs.ogbench_cube.floor import FLOORS, FloorColours, random_floor
from swmctl.envs.ogbench_cube.oracles import DEFAULT_NOISE_SCALE, DEFAULT_RANDOM_PROB, make_policy
from swmctl.envs.ogbench_cube.tasks import CUBE_NAMES, Task, parse_task
from swmctl.errors import SwmctlError

MAX_STEPS = 200  # paper: 200 steps at 10 Hz
POLICIES: tuple[str, ...] = ("expert", "noisy", "play", "random", "mix", "diffusion", "planner")
NEEDS_TASK = ("expert", "noisy", "mix", "diffusion", "planner")
POLICY_EXECUTE = 4  # --policy diffusion: actions executed per proposal (the planners' loop)
# --policy diffusion: std of the Gaussian noise on each executed action (actions lie in [-1, 1]);
# the base's own samples already vary, the noise only widens the states the trunk visits
DEFAULT_POLICY_NOISE = 0.05
NOISY = ("noisy", "mix")
RENDER_MODES = ("replay", "replay_full", "inline")

_SIM_ENV: list[Any] = []  # per-process state env (creating one takes seconds)
_INLINE_ENVS: dict[bool, Any] = {}


def _sim_env() -> Any:
    if not _SIM_ENV:
        _SIM_ENV.append(make_cube_env(ob_type="states", ood=False))
    return _SIM_ENV[0]


def _inline_env(ood: bool) -> Any:
    env = _INLINE_ENVS.get(ood)
    if env is None:
        from swmctl.envs.ogbench_cube.gl import gl_errors

        env = make_cube_env(ob_type="pixels", ood=ood, size=IMAGE_SIZE)
        with gl_errors():
            env.reset(seed=0)  # creates the GL context
        _INLINE_ENVS[ood] = env
    return env


def background(cfg: CollectConfig) -> str:
    """The floor of a (checked) config's episodes: default | ood | random (one colour per episode)."""
    return "ood" if cfg.ood else cfg.extra.get("floor", "default")


def episode_floor(cfg: CollectConfig, seed: int) -> FloorColours | None:
    """The checker colours of episode ``seed``'s floor when they are its own (``--random-floor``)."""
    return random_floor(seed) if cfg.extra.get("floor") == "random" else None


def sub_policy(policy: str, seed: int) -> str:
    """The policy that actually runs for ``seed`` ("mix" alternates noisy / play by seed parity)."""
    if policy == "mix":
        return "noisy" if seed % 2 == 0 else "play"
    return policy


class OGBenchCubeWorld:
    """:class:`swmctl.envs.base.World` for OGBench's four-cube scene."""

    name = "ogbench"
    policies = POLICIES

    def check_config(self, cfg: CollectConfig) -> CollectConfig:
        if cfg.policy not in POLICIES:
            raise SwmctlError(f"unknown policy {cfg.policy!r} for env ogbench: choose one of {', '.join(POLICIES)}")
        proposed = cfg.policy in PROPOSED
        cfg.check_trunk_runs()
        cfg.check_branches()
        from swmctl.envs.ogbench_cube.branches import KINDS as BRANCH_KINDS

        # a planner trunk plans one chunk at a time: only the base it plans from (--planner-base) has samples
        cfg.check_branch_kinds(BRANCH_KINDS, has_policy=cfg.has_policy_samples)
        task: str | None = None
        if cfg.task is not None:
            task = parse_task(cfg.task).name
        elif cfg.policy in NEEDS_TASK:
            raise SwmctlError(f"policy {cfg.policy!r} needs --task, e.g. reach_red or stack_blue_yellow")
        noise, rand = cfg.noise_scale, cfg.random_prob
        if cfg.policy in NOISY:
            noise = DEFAULT_NOISE_SCALE if noise is None else float(noise)
            rand = DEFAULT_RANDOM_PROB if rand is None else float(rand)
            if not (np.isfinite(noise) and noise >= 0) or not 0 <= rand <= 1:
                raise SwmctlError(f"need noise_scale >= 0 and 0 <= random_prob <= 1, got {noise}, {rand}")
        elif proposed:
            if rand is not None:
                raise SwmctlError(f"--random-prob applies to policies noisy and mix, not {cfg.policy!r}")
            noise = DEFAULT_POLICY_NOISE if noise is None else float(noise)
            if not (np.isfinite(noise) and noise >= 0):
                raise SwmctlError(f"--noise-scale must be a finite number >= 0, got {cfg.noise_scale}")
        elif noise is not None or rand is not None:
            raise SwmctlError(f"--noise-scale applies to policies noisy, mix, diffusion and planner, --random-prob to noisy "
                              f"and mix; not to {cfg.policy!r}")
        steps = MAX_STEPS if cfg.max_steps is None else int(cfg.max_steps)
        if steps < 1:
            raise SwmctlError(f"--max-steps must be >= 1, got {steps}")
        extra = dict(cfg.extra)
        unknown = set(extra) - {"render", "floor"}
        if unknown:
            raise SwmctlError(f"unknown ogbench option(s) {sorted(unknown)}: the options are 'render' and 'floor'")
        extra.setdefault("render", "replay")
        if extra["render"] not in RENDER_MODES:
            raise SwmctlError(f"unknown render mode {extra['render']!r}: choose one of {', '.join(RENDER_MODES)}")
        floor = extra.get("floor", "default")
        if floor not in FLOORS:
            raise SwmctlError(f"unknown floor {floor!r}: choose one of {', '.join(FLOORS)}")
        if floor == "random":
            if cfg.ood:
                raise SwmctlError("--random-floor and --ood exclude each other: the OOD floor is the test colour "
                                  "that random floors hold out")
            if extra["render"] == "inline":
                raise SwmctlError("--random-floor needs a replay render mode (frames are rendered from the states)")
        else:
            extra.pop("floor", None)  # the default is left out, so older manifests still match
        return replace(cfg, task=task, noise_scale=noise, random_prob=rand, max_steps=steps, extra=extra)

    def collect_episode(self, cfg: CollectConfig, seed: int, proposer: Any = None) -> tuple[Episode, EpisodeTimings]:
        """One trunk episode (and its branches when ``cfg.branches``); ``proposer`` (a
        :class:`~swmctl.policies.proposer.PolicyProposer`, or for ``planner`` a
        :class:`~swmctl.planning.trunk.PlannerProposer`) drives ``--policy diffusion | planner``."""
        from swmctl.envs.ogbench_cube.render import get_renderer

        cfg = self.check_config(cfg)
        if (cfg.policy in PROPOSED) != (proposer is not None):
            raise SwmctlError("--policy diffusion and planner, and only they, need a proposer")
        t_start = time.perf_counter()
        timings = EpisodeTimings()
        policy_name = sub_policy(cfg.policy, seed)
        mode = cfg.extra["render"]
        if proposer is not None:  # the frames the policy read are the episode's frames
            sim = simulate_policy(cfg, seed, proposer)
            render_s = sim.render_seconds
        else:
            env = _inline_env(cfg.ood) if mode == "inline" else _sim_env()
            acc = [0.0]
            if mode == "inline":
                _time_renders(env, acc)
            sim = simulate(cfg, seed, env, record_frames=(mode == "inline"))
            render_s = acc[0]
        timings.physics = sim.seconds - render_s
        states, success = sim.states, sim.success

        floor = episode_floor(cfg, seed)
        if sim.frames and floor is None:  # rendered while simulating (inline mode, or a base-policy trunk)
            rgb = np.stack(sim.frames).astype(np.uint8)
            timings.render = render_s
        else:  # a base policy read its frames on the default floor; the episode's are on its own
            t1 = time.perf_counter()
            rgb = get_renderer(cfg.ood, fast=(mode == "replay"), size=IMAGE_SIZE).render_many(
                states["qpos"], states["qvel"], floor=floor)
            timings.render = render_s + time.perf_counter() - t1
        first = int(np.argmax(success)) if success.any() else -1
        attrs: dict[str, Any] = {
            "env": "ogbench", "seed": int(seed), "policy": cfg.policy, "sub_policy": policy_name, "task": cfg.task,
            "success": bool(success.any()), "success_step": first, "cube_names": list(CUBE_NAMES),
            "background": background(cfg), "ood": bool(cfg.ood),
            "control_hz": round(1.0 / CONTROL_TIMESTEP), "render": mode,
        }
        if floor is not None:
            attrs["floor_rgb"] = [list(c) for c in floor]
        if policy_name == "noisy":
            attrs["noise_xi"] = float(getattr(sim.policy, "xi", 0.0))
        if proposer is not None:
            attrs.update(policy_run=str(cfg.policy_run), noise_scale=float(cfg.noise_scale))
        ep = Episode(seed=int(seed), rgb=rgb, actions=sim.actions, states=states, attrs=attrs, branches=sim.branches)
        timings.branch, timings.branch_states = sim.branch_seconds, sim.branch_states
        timings.total = time.perf_counter() - t_start
        return ep, timings

    def object_names(self, attrs: dict[str, Any]) -> list[str]:
        return [f"{c} cube" for c in attrs["cube_names"]]

    def image_positions(self, states: dict[str, np.ndarray], attrs: dict[str, Any]) -> np.ndarray:
        from swmctl.envs.ogbench_cube.camera import image_positions

        return image_positions(states)

    def graded_points(self, states: dict[str, np.ndarray], attrs: dict[str, Any]) -> np.ndarray:
        """Cube centres, then the pinch site, in metres (world frame): the cubes leave the table
        plane, and one above another looks near in the image, so the graded loss measures in 3-D."""
        cubes = np.asarray(states["cube_pos"], np.float32)
        return np.concatenate([cubes, np.asarray(states["gripper_pos"], np.float32)[:, None]], 1)

    def env_meta(self, cfg: CollectConfig) -> dict[str, Any]:
        from swmctl.envs.ogbench_cube.gl import import_mujoco

        mujoco = import_mujoco()
        import ogbench

        cfg = self.check_config(cfg)
        return {
            "env_name": "ogbench", "type": "swmctl.ogbench_cube",
            "env_kwargs": {
                "ogbench_env_id": ENV_ID, "mode": "data_collection", "permute_blocks": False,
                "physics_timestep": PHYSICS_TIMESTEP, "control_timestep": CONTROL_TIMESTEP,
                "physics_steps_per_action": round(CONTROL_TIMESTEP / PHYSICS_TIMESTEP),
                "image_size": IMAGE_SIZE, "camera": CAMERA, "cube_names": list(CUBE_NAMES),
                "background": background(cfg), "render": cfg.extra["render"],
                "action": ["dx", "dy", "dz", "dyaw", "gripper(+1 closes)"],
                "action_scale": [0.05, 0.05, 0.05, 0.3, 1.0],
            },
            "versions": {"ogbench": getattr(ogbench, "__version__", "?"), "mujoco": mujoco.__version__},
        }


@dataclass
class SimResult:
    """One simulated (not rendered) episode."""

    actions: np.ndarray  # (T, 5) float32
    states: dict[str, np.ndarray]  # the stored schema, T+1 entries each
    success: np.ndarray  # (T+1,) bool
    frames: list[np.ndarray]  # only when the env renders observations (inline mode)
    seconds: float  # reset + policy + physics of the trunk
    policy: Any
    branches: BranchSet | None = None  # counterfactual chunks (cfg.branches > 0)
    branch_seconds: float = 0.0
    branch_states: int = 0  # simulated branch steps
    render_seconds: float = 0.0  # frames rendered while simulating (a base-policy trunk)


def simulate(cfg: CollectConfig, seed: int, env: Any | None = None, record_frames: bool = False) -> SimResult:
    """Run the (checked) config's policy from ``reset(seed)`` in ``env`` (default: the state env)."""
    from swmctl.envs.ogbench_cube.branches import BranchRoller, shadow_env
    from swmctl.envs.ogbench_cube.predicates import compute_states, success_per_step

    env = _sim_env() if env is None else env
    if cfg.branches:
        shadow_env()  # created once per process, outside the episode's timings like the trunk env
    task: Task | None = parse_task(cfg.task) if cfg.task else None
    t0 = time.perf_counter()
    np.random.seed(seed)  # OGBench's oracles draw from the global RNG
    policy = make_policy(sub_policy(cfg.policy, seed), task, cfg.noise_scale, cfg.random_prob)
    ob, info = env.reset(seed=seed)
    frames = [ob] if record_frames else []
    policy.reset(env, ob, info)
    cm = _contact_model(env)
    roller = (BranchRoller(env, cfg.branches, cfg.branch_horizon, task, cm, kinds=list(cfg.branch_kinds) or None)
              if cfg.branches else None)
    # Branches draw from their own stream, so the trunk is the same with or without them.
    branch_rng = np.random.default_rng([seed, 2])
    branch_s = 0.0
    qpos, qvel, actions = [info["qpos"]], [info["qvel"]], []
    for step in range(int(cfg.max_steps or MAX_STEPS)):
        if roller is not None and step % cfg.branch_every == 0:
            tb = time.perf_counter()
            roller.roll(step, policy, ob, info, branch_rng)
            branch_s += time.perf_counter() - tb
        action = policy.act(env, ob, info)
        ob, _, _, _, info = env.step(action)
        actions.append(action)
        qpos.append(info["qpos"])
        qvel.append(info["qvel"])
        if record_frames:
            frames.append(ob)
    seconds = time.perf_counter() - t0 - branch_s
    states, pads = compute_states(cm.model, np.asarray(qpos, np.float64), np.asarray(qvel, np.float64), contacts=cm)
    return SimResult(actions=np.asarray(actions, np.float32), states=states, success=success_per_step(task, states, pads),
                     frames=frames, seconds=seconds, policy=policy,
                     branches=None if roller is None else roller.branch_set(), branch_seconds=branch_s,
                     branch_states=0 if roller is None else roller.steps)


_POLICY_ENVS: dict[bool, Any] = {}


def _policy_env(ood: bool) -> Any:
    """The per-process evaluation env a base-policy trunk runs in (cached: it builds a renderer)."""
    env = _POLICY_ENVS.get(ood)
    if env is None:
        from swmctl.envs.ogbench_cube.gym_env import CubeWorldEnv

        env = _POLICY_ENVS[ood] = CubeWorldEnv(task=None, ood=ood, max_steps=10**9)
    return env


def simulate_policy(cfg: CollectConfig, seed: int, proposer: Any) -> SimResult:
    """A base-policy trunk from ``reset(seed)``: ``proposer`` reads the frames the evaluation env
    renders, proposes every ``POLICY_EXECUTE`` actions, and each executed action gets Gaussian
    noise of std ``cfg.noise_scale``. Its branches' oracle kinds use the task's expert, reset at
    each branch point (a base policy has no oracle of its own); its policy branches are fresh
    samples of the base from the branch point. The trunk's and the branches' randomness are
    separate streams of the seed, so the trunk is the same with or without branches."""
    import torch

    from swmctl.envs.ogbench_cube.branches import BranchRoller, shadow_env
    from swmctl.envs.ogbench_cube.oracles import ExpertPolicy
    from swmctl.envs.ogbench_cube.predicates import compute_states, success_per_step

    env = _policy_env(cfg.ood)
    if cfg.branches:
        shadow_env()
    assert cfg.task is not None  # check_config: a proposed trunk needs --task
    task = parse_task(cfg.task)
    t0 = time.perf_counter()
    np.random.seed(seed)  # the expert oracles of the branch points draw from the global RNG
    rng = np.random.default_rng([seed, 1])
    gen = torch.Generator().manual_seed(int(seed))
    branch_rng, branch_gen = np.random.default_rng([seed, 2]), torch.Generator().manual_seed(int(seed) + 1)
    render_s = time.perf_counter()
    frame, info = env.reset(seed=seed)
    render_s = time.perf_counter() - render_s
    proposer.reset()
    proposer.observe(frame, info)
    sampler = policy_sampler(cfg, proposer)
    ob, raw = env.sim_reading
    cm = _contact_model(env.sim)
    roller = (BranchRoller(env.sim, cfg.branches, cfg.branch_horizon, task, cm, kinds=policy_branch_kinds(cfg),
                           propose=lambda n: sampler.propose(n, branch_gen)) if cfg.branches else None)
    branch_s = 0.0
    frames, qpos, qvel, actions = [frame], [raw["qpos"]], [raw["qvel"]], []
    chunk: list[np.ndarray] = []
    for step in range(int(cfg.max_steps or MAX_STEPS)):
        if roller is not None and step % cfg.branch_every == 0:
            tb = time.perf_counter()
            oracle = ExpertPolicy(task)
            oracle.reset(env.sim, ob, raw)
            roller.roll(step, oracle, ob, raw, branch_rng)
            branch_s += time.perf_counter() - tb
        if not chunk:
            chunk = list(np.asarray(proposer.propose(1, gen))[0][:POLICY_EXECUTE])
        action = np.clip(chunk.pop(0) + rng.normal(0.0, cfg.noise_scale, 5), -1.0, 1.0).astype(np.float32)
        tr = time.perf_counter()
        frame, _, _, _, info = env.step(action)
        render_s += time.perf_counter() - tr  # the step's physics is in here too: a small share
        proposer.observe(frame, info)
        ob, raw = env.sim_reading
        frames.append(frame)
        actions.append(action)
        qpos.append(raw["qpos"])
        qvel.append(raw["qvel"])
    seconds = time.perf_counter() - t0 - branch_s
    states, pads = compute_states(cm.model, np.asarray(qpos, np.float64), np.asarray(qvel, np.float64), contacts=cm)
    return SimResult(actions=np.asarray(actions, np.float32), states=states, success=success_per_step(task, states, pads),
                     frames=frames, seconds=seconds, policy=proposer,
                     branches=None if roller is None else roller.branch_set(), branch_seconds=branch_s,
                     branch_states=0 if roller is None else roller.steps, render_seconds=render_s)


def policy_branch_kinds(cfg: CollectConfig) -> list[str]:
    """The branch kinds of a proposed trunk: ``cfg.branch_kinds``, else for a base policy half
    (rounded up) the base's own samples and the rest the world's mix; for a planner without a
    base (--planner-base) the mix."""
    from swmctl.envs.ogbench_cube.branches import branch_plan

    if cfg.branch_kinds:
        return list(cfg.branch_kinds)
    if not cfg.has_policy_samples:
        return branch_plan(cfg.branches)
    n_policy = (cfg.branches + 1) // 2
    return ["policy"] * n_policy + branch_plan(cfg.branches - n_policy)


_CONTACTS: dict[int, Any] = {}


def _contact_model(env: Any) -> Any:
    from swmctl.envs.ogbench_cube.predicates import ContactModel

    cm = _CONTACTS.get(id(env))
    if cm is None:
        cm = _CONTACTS[id(env)] = ContactModel(env._model)
    return cm


def _time_renders(env: Any, acc: list[float]) -> None:
    """Wrap ``env.render`` once so inline runs can report their render time."""
    if getattr(env, "_swm_timed", False):
        env._swm_acc = acc
        return
    inner = env.render
    env._swm_acc = acc

    def timed(*a: Any, **k: Any) -> Any:
        t = time.perf_counter()
        try:
            return inner(*a, **k)
        finally:
            env._swm_acc[0] += time.perf_counter() - t

    env.render = timed
    env._swm_timed = True


WORLD = OGBenchCubeWorld()
