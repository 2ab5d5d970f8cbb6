"""The OGBench cube world for ``swmctl collect --env ogbench``.

Episodes are simulated in OGBench's state env (~2-4 ms per 10 Hz action, policy included), their
``qpos``/``qvel`` saved, privileged labels computed from each saved state after ``mj_forward``,
and frames rendered afterwards by replaying the states in a cached visual env (see
:mod:`render`). Everything is a function of the seed: ``reset(seed=seed)`` seeds the env's RNG
and ``np.random.seed(seed)`` seeds the global RNG that OGBench's oracles draw from.

With ``cfg.branches``, every ``cfg.branch_every`` trunk steps ``cfg.branches`` alternative chunks
of ``cfg.branch_horizon`` 10 Hz actions are rolled out (physics only) from the trunk state and
stored as ``Episode.branches`` (see :mod:`branches`).

Policies: expert, noisy, play, random, and ``mix`` (the paper's suboptimal data: even seeds run
the noisy expert, odd seeds run play; ``attrs["sub_policy"]`` says which).

``cfg.extra``: ``{"render": "replay"}`` (default: replay with shadows off, the arm links hidden
and no MSAA), ``"replay_full"`` (replay with OGBench's default visuals) or ``"inline"`` (OGBench's
visual env, rendering while it steps: the slow baseline of the benchmark).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from swmctl.data.episode import BranchSet, Episode
from swmctl.envs.base import CollectConfig, EpisodeTimings
from swmctl.envs.ogbench_cube.env import (
    CAMERA,
    CONTROL_TIMESTEP,
    ENV_ID,
    IMAGE_SIZE,
    PHYSICS_TIMESTEP,
    make_cube_env,
)
from swmctl.envs.ogbench_cube.oracles import DEFAULT_NOISE_SCALE, DEFAULT_RANDOM_PROB, make_policy
from swmctl.envs.ogbench_cube.tasks import CUBE_NAMES, Task, parse_task
from swmctl.errors import SwmctlError

MAX_STEPS = 200  # paper: 200 steps at 10 Hz
POLICIES: tuple[str, ...] = ("expert", "noisy", "play", "random", "mix")
NEEDS_TASK = ("expert", "noisy", "mix")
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
        if cfg.policy == "diffusion" or cfg.policy_run:
            raise SwmctlError("--policy diffusion / --policy-run are not available for env ogbench (langtable only)")
        if cfg.policy not in POLICIES:
            raise SwmctlError(f"unknown policy {cfg.policy!r} for env ogbench: choose one of {', '.join(POLICIES)}")
        cfg.check_branches()
        from swmctl.envs.ogbench_cube.branches import KINDS as BRANCH_KINDS

        cfg.check_branch_kinds(BRANCH_KINDS, has_policy=False)
        task: str | None = None
        if cfg.task is not None:
            task = parse_task(cfg.task).name
        elif cfg.policy in NEEDS_TASK:
            raise SwmctlError(f"policy {cfg.policy!r} needs --task, e.g. reach_red or stack_blue_yellow")
        noise, rand = cfg.noise_scale, cfg.random_prob
        if cfg.policy in NOISY:
            noise = DEFAULT_NOISE_SCALE if noise is None else float(noise)
            rand = DEFAULT_RANDOM_PROB if rand is None else float(rand)
            if noise < 0 or not 0 <= rand <= 1:
                raise SwmctlError(f"need noise_scale >= 0 and 0 <= random_prob <= 1, got {noise}, {rand}")
        elif noise is not None or rand is not None:
            raise SwmctlError(f"--noise-scale/--random-prob apply to policies noisy and mix, not {cfg.policy!r}")
        steps = MAX_STEPS if cfg.max_steps is None else int(cfg.max_steps)
        if steps < 1:
            raise SwmctlError(f"--max-steps must be >= 1, got {steps}")
        extra = dict(cfg.extra)
        unknown = set(extra) - {"render"}
        if unknown:
            raise SwmctlError(f"unknown ogbench option(s) {sorted(unknown)}: the only one is 'render'")
        extra.setdefault("render", "replay")
        if extra["render"] not in RENDER_MODES:
            raise SwmctlError(f"unknown render mode {extra['render']!r}: choose one of {', '.join(RENDER_MODES)}")
        return replace(cfg, task=task, noise_scale=noise, random_prob=rand, max_steps=steps, extra=extra)

    def collect_episode(self, cfg: CollectConfig, seed: int) -> tuple[Episode, EpisodeTimings]:
        from swmctl.envs.ogbench_cube.render import get_renderer

        cfg = self.check_config(cfg)
        t_start = time.perf_counter()
        timings = EpisodeTimings()
        policy_name = sub_policy(cfg.policy, seed)
        mode = cfg.extra["render"]
        env = _inline_env(cfg.ood) if mode == "inline" else _sim_env()
        render_s = [0.0]
        if mode == "inline":
            _time_renders(env, render_s)

        sim = simulate(cfg, seed, env, record_frames=(mode == "inline"))
        timings.physics = sim.seconds - render_s[0]
        states, success = sim.states, sim.success

        if mode == "inline":
            rgb = np.stack(sim.frames).astype(np.uint8)
            timings.render = render_s[0]
        else:
            t1 = time.perf_counter()
            rgb = get_renderer(cfg.ood, fast=(mode == "replay"), size=IMAGE_SIZE).render_many(states["qpos"], states["qvel"])
            timings.render = time.perf_counter() - t1
        first = int(np.argmax(success)) if success.any() else -1
        attrs: dict[str, Any] = {
            "env": "ogbench", "seed": int(seed), "policy": cfg.policy, "sub_policy": policy_name, "task": cfg.task,
            "success": bool(success.any()), "success_step": first, "cube_names": list(CUBE_NAMES),
            "background": "ood" if cfg.ood else "default", "ood": bool(cfg.ood),
            "control_hz": round(1.0 / CONTROL_TIMESTEP), "render": mode,
        }
        if policy_name == "noisy":
            attrs["noise_xi"] = float(getattr(sim.policy, "xi", 0.0))
        ep = Episode(seed=int(seed), rgb=rgb, actions=sim.actions, states=states, attrs=attrs, branches=sim.branches)
        timings.branch, timings.branch_states = sim.branch_seconds, sim.branch_states
        timings.total = time.perf_counter() - t_start
        return ep, timings

    def object_names(self, attrs: dict[str, Any]) -> list[str]:
        return [f"{c} cube" for c in attrs["cube_names"]]

    def image_positions(self, states: dict[str, np.ndarray], attrs: dict[str, Any]) -> np.ndarray:
        from swmctl.envs.ogbench_cube.camera import image_positions

        return image_positions(states)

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
                "background": "ood" if cfg.ood else "default", "render": cfg.extra["render"],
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
