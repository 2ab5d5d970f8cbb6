"""The LangTable world as the collect pipeline sees it (``swmctl collect --env langtable``)."""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from swmctl.data.episode import Episode
from swmctl.envs.base import PROPOSED_POLICIES as PROPOSED, CollectConfig, EpisodeTimings, policy_sampler
from swmctl.envs.langtable import scene as S
from swmctl.envs.langtable.blocks import BLOCK_HEIGHT, display_name
from swmctl.envs.langtable.env import EPISODE_STEPS, LangTableEnv
from swmctl.envs.langtable.oracles import RANDOM_LIMIT, NoisyPolicy, PlayPolicy, Policy, RandomPolicy, TaskOracle
from swmctl.envs.langtable.branches import KINDS as BRANCH_KINDS
from swmctl.envs.langtable.branches import BranchRoller, stack_branches
from swmctl.envs.langtable.tasks import block_set_for, parse_task
from swmctl.errors import SwmctlError
from swmctl.data.saqa.families_langtable import TOUCH_DIST

DEFAULT_NOISE_SCALE = 0.01
DEFAULT_RANDOM_PROB = 0.1
DEFAULT_POLICY_NOISE = 0.003  # --policy diffusion | planner: Gaussian noise on the executed actions
POLICY_EXECUTE = 4  # --policy diffusion | planner: actions executed per proposed chunk (the planner's loop)
# Expert pushes succeed at a centre distance of 0.075 m, but the task spec's main question asks
# "touching" (< 0.05 m): after success an expert push episode goes on (the oracle aims at 0.05 m)
# until the blocks touch, for at most this many steps, so "touching: yes after a push" is in the data.
CONTACT_EXTRA_STEPS = 20


def make_policy(cfg: CollectConfig) -> Policy:
    if cfg.policy == "expert":
        return TaskOracle()
    if cfg.policy == "noisy":
        return NoisyPolicy(TaskOracle(), cfg.noise_scale, cfg.random_prob)
    if cfg.policy == "random":
        return RandomPolicy(RANDOM_LIMIT)
    if cfg.policy == "play":
        return PlayPolicy()
    raise SwmctlError(f"unknown LangTable policy {cfg.policy!r}")


class LangTableWorld:
    name = "langtable"
    policies = ("expert", "noisy", "random", "play", "diffusion", "planner")

    def __init__(self) -> None:
        self._envs: dict[tuple, LangTableEnv] = {}

    def check_config(self, cfg: CollectConfig) -> CollectConfig:
        if cfg.policy not in self.policies:
            raise SwmctlError(f"unknown policy {cfg.policy!r} for langtable: choose one of {', '.join(self.policies)}")
        if cfg.policy in ("expert", "noisy", *PROPOSED) and not cfg.task:
            raise SwmctlError(f"--policy {cfg.policy} needs --task (e.g. push_red_moon_to_blue_cube)")
        cfg.check_branches()
        cfg.check_branch_kinds(BRANCH_KINDS, has_policy=cfg.has_policy_samples)
        if cfg.extra.get("floor", "default") != "default":
            raise SwmctlError("--random-floor is an OGBench option (LangTable's board has one colour)")
        cfg.check_trunk_runs()
        if cfg.task:
            block_set_for(parse_task(cfg.task), cfg.ood)
        noise = DEFAULT_NOISE_SCALE if cfg.noise_scale is None else float(cfg.noise_scale)
        prob = DEFAULT_RANDOM_PROB if cfg.random_prob is None else float(cfg.random_prob)
        if cfg.policy in PROPOSED:
            noise = DEFAULT_POLICY_NOISE if cfg.noise_scale is None else float(cfg.noise_scale)
            prob = 0.0
        elif cfg.policy != "noisy":
            noise, prob = 0.0, 0.0
        if not (np.isfinite(noise) and noise >= 0):
            raise SwmctlError(f"--noise-scale must be a finite number >= 0, got {cfg.noise_scale}")
        if not (0.0 <= prob <= 1.0):
            raise SwmctlError(f"--random-prob must be in [0, 1], got {cfg.random_prob}")
        steps = EPISODE_STEPS if cfg.max_steps is None else int(cfg.max_steps)
        if steps < 1:
            raise SwmctlError(f"--max-steps must be >= 1, got {cfg.max_steps}")
        return replace(cfg, noise_scale=noise, random_prob=prob, max_steps=steps)

    def env_meta(self, cfg: CollectConfig) -> dict[str, Any]:
        return {"env_name": "langtable", "type": "swmctl", "env_kwargs": {
            "task": cfg.task, "ood": cfg.ood, "max_steps": cfg.max_steps, "control_hz": 10,
            "image_size": [S.IMAGE_H, S.IMAGE_W], "action_limit": 0.03}}

    def object_names(self, attrs: dict[str, Any]) -> list[str]:
        return [display_name(b) for b in attrs["block_names"]]

    def image_positions(self, states: dict[str, np.ndarray], attrs: dict[str, Any]) -> np.ndarray:
        blocks, peg = np.asarray(states["block_xy"]), np.asarray(states["peg_xy"])
        t = len(peg)
        xyz = np.concatenate([
            np.concatenate([blocks, np.full((t, blocks.shape[1], 1), BLOCK_HEIGHT / 2)], -1),
            np.concatenate([peg, np.full((t, 1), S.PEG_Z)], -1)[:, None]], 1)
        px = S.world_to_pixel(xyz)  # (col, row) in pixels
        return np.stack([px[..., 1] / S.IMAGE_H * 2 - 1, px[..., 0] / S.IMAGE_W * 2 - 1], -1).astype(np.float32)

    def graded_points(self, states: dict[str, np.ndarray], attrs: dict[str, Any]) -> np.ndarray:
        """Image positions with columns scaled to rows (units of half the image height, about 25 cm
        on the table): every object lies on the table plane, so image distances order outcomes as
        metric ones do, and the shipped recipes' margin (0.02, about 0.5 cm) is in these units."""
        return self.image_positions(states, attrs) * np.array([1.0, S.IMAGE_W / S.IMAGE_H], np.float32)

    def _env(self, cfg: CollectConfig) -> LangTableEnv:
        key = (cfg.task, cfg.ood, cfg.max_steps, cfg.policy == "play")
        env = self._envs.get(key)
        if env is None:
            # Play data runs the whole episode: it does not stop at a task's success.
            env = self._envs[key] = LangTableEnv(task=cfg.task, ood=cfg.ood, max_steps=cfg.max_steps,
                                                 terminate_on_success=cfg.policy != "play")
        return env

    def collect_episode(self, cfg: CollectConfig, seed: int, proposer: Any = None) -> tuple[Episode, EpisodeTimings]:
        """One trunk episode (and its branches when ``cfg.branches``); ``proposer`` (a
        :class:`~swmctl.policies.proposer.PolicyProposer`, or for ``planner`` a
        :class:`~swmctl.planning.trunk.PlannerProposer`) drives ``--policy diffusion | planner``."""
        t0 = time.perf_counter()
        env = self._env(cfg)
        env.scene.timers = S.SceneTimers()
        proposed = cfg.policy in PROPOSED
        if proposed and proposer is None:
            raise SwmctlError(f"--policy {cfg.policy} needs a proposer")
        # a proposed trunk has no scripted expert of its own: the task oracle (re-planned at
        # every branch point) gives its branches the oracle kinds
        policy = TaskOracle() if proposed else make_policy(cfg)
        obs, info = env.reset(seed=seed)
        # The policy's randomness is its own stream, derived from the seed (not the env's);
        # branches draw from another stream, so the trunk is the same with or without them.
        rng = np.random.default_rng([seed, 1])
        branch_rng = np.random.default_rng([seed, 2])
        gen = branch_gen = None
        if proposed:
            import torch

            # the base's samples at the branch points draw from their own generator too (they used
            # to share the trunk's, so a diffusion trunk changed when branches were added)
            gen, branch_gen = torch.Generator().manual_seed(int(seed)), torch.Generator().manual_seed(int(seed) + 1)
            proposer.reset()
            proposer.observe(obs, info)
        policy.reset(info, rng)
        roller = None
        if cfg.branches:
            sampler = policy_sampler(cfg, proposer)  # None for a scripted trunk (no proposer)
            propose = (lambda n: sampler.propose(n, branch_gen)) if sampler is not None else None
            roller = BranchRoller(env, cfg.branches, cfg.branch_horizon, propose, kinds=list(cfg.branch_kinds) or None)
        frames, actions, states = [obs], [], [env.state()]
        b_start: list[int] = []
        b_kind: list[int] = []
        b_act: list[np.ndarray] = []
        b_states: list[dict[str, np.ndarray]] = []
        b_time, b_steps = 0.0, 0
        success = bool(info["success"])
        push_final = env.task is not None and env.task.subgoals[-1].kind == "push"
        extra = 0
        chunk: list[np.ndarray] = []
        try:
            for step in range(cfg.max_steps):
                if roller is not None and step % cfg.branch_every == 0:
                    tb = time.perf_counter()
                    a_list, s_list, k_list, n = roller.roll(step, policy, info, branch_rng)
                    b_start += [step] * len(a_list)
                    b_kind += k_list
                    b_act += a_list
                    b_states += s_list
                    b_steps += n
                    b_time += time.perf_counter() - tb
                if proposed:
                    if not chunk:
                        chunk = list(proposer.propose(1, gen)[0][:POLICY_EXECUTE])
                    a = chunk.pop(0) + rng.normal(0.0, cfg.noise_scale, 2)
                else:
                    a = policy.act(info)
                a = np.clip(a, -0.03, 0.03).astype(np.float32)
                obs, _, terminated, truncated, info = env.step(a)
                if proposed:
                    proposer.observe(obs, info)
                actions.append(a)
                frames.append(obs)
                states.append(env.state())
                success = success or bool(info["success"])
                if success and push_final and cfg.policy in ("expert", "noisy") and not truncated:
                    # go on until the pushed blocks touch (see CONTACT_EXTRA_STEPS)
                    g = env.task.subgoals[-1]
                    xy, names = info["block_xy"], list(env.block_names)
                    touching = np.linalg.norm(xy[names.index(g.block)] - xy[names.index(g.other)]) < TOUCH_DIST
                    if touching or extra >= CONTACT_EXTRA_STEPS:
                        break
                    extra += 1
                    continue
                if terminated or truncated:
                    break
        finally:  # the shadow pybullet client goes with the episode, also on an error
            if roller is not None:
                roller.close()
        ep = Episode(
            seed=seed,
            rgb=np.stack(frames),
            actions=np.stack(actions) if actions else np.zeros((0, 2), np.float32),
            states={k: np.stack([s[k] for s in states]).astype(np.float32) for k in states[0]},
            attrs={"env": "langtable", "policy": cfg.policy, "task": cfg.task or "", "success": success,
                   "block_set": env.block_set, "block_names": list(env.block_names), "ood": cfg.ood,
                   "task_spec": info["task"], "noise_scale": cfg.noise_scale, "random_prob": cfg.random_prob,
                   "control_hz": 10},
            branches=stack_branches(b_start, b_kind, b_act, b_states),
        )
        timings = EpisodeTimings(total=time.perf_counter() - t0, render=env.scene.timers.render,
                                 physics=env.scene.timers.physics, branch=b_time, branch_states=b_steps)
        return ep, timings


WORLD = LangTableWorld()
