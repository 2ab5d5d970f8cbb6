"""The LangTable world as the collect pipeline sees it (``swmctl collect --env langtable``)."""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from swmctl.data.episode import Episode
from swmctl.envs.base import CollectConfig, EpisodeTimings
from swmctl.envs.langtable import scene as S
from swmctl.envs.langtable.blocks import BLOCK_HEIGHT, display_name
from swmctl.envs.langtable.env import EPISODE_STEPS, LangTableEnv
from swmctl.envs.langtable.oracles import RANDOM_LIMIT, NoisyPolicy, PlayPolicy, Policy, RandomPolicy, TaskOracle
from swmctl.envs.langtable.tasks import block_set_for, parse_task
from swmctl.errors import SwmctlError

DEFAULT_NOISE_SCALE = 0.01
DEFAULT_RANDOM_PROB = 0.1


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
    policies = ("expert", "noisy", "random", "play")

    def __init__(self) -> None:
        self._envs: dict[tuple, LangTableEnv] = {}

    def check_config(self, cfg: CollectConfig) -> CollectConfig:
        if cfg.policy not in self.policies:
            raise SwmctlError(f"unknown policy {cfg.policy!r} for langtable: choose one of {', '.join(self.policies)}")
        if cfg.policy in ("expert", "noisy") and not cfg.task:
            raise SwmctlError(f"--policy {cfg.policy} needs --task (e.g. push_red_moon_to_blue_cube)")
        if cfg.task:
            block_set_for(parse_task(cfg.task), cfg.ood)
        noise = DEFAULT_NOISE_SCALE if cfg.noise_scale is None else float(cfg.noise_scale)
        prob = DEFAULT_RANDOM_PROB if cfg.random_prob is None else float(cfg.random_prob)
        if cfg.policy != "noisy":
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

    def _env(self, cfg: CollectConfig) -> LangTableEnv:
        key = (cfg.task, cfg.ood, cfg.max_steps, cfg.policy == "play")
        env = self._envs.get(key)
        if env is None:
            # Play data runs the whole episode: it does not stop at a task's success.
            env = self._envs[key] = LangTableEnv(task=cfg.task, ood=cfg.ood, max_steps=cfg.max_steps,
                                                 terminate_on_success=cfg.policy != "play")
        return env

    def collect_episode(self, cfg: CollectConfig, seed: int) -> tuple[Episode, EpisodeTimings]:
        t0 = time.perf_counter()
        env = self._env(cfg)
        env.scene.timers = S.SceneTimers()
        policy = make_policy(cfg)
        obs, info = env.reset(seed=seed)
        # The policy's randomness is its own stream, derived from the seed (not the env's).
        policy.reset(info, np.random.default_rng([seed, 1]))
        frames, actions, states = [obs], [], [env.state()]
        success = bool(info["success"])
        for _ in range(cfg.max_steps):
            a = np.clip(policy.act(info), -0.03, 0.03).astype(np.float32)
            obs, _, terminated, truncated, info = env.step(a)
            actions.append(a)
            frames.append(obs)
            states.append(env.state())
            success = success or bool(info["success"])
            if terminated or truncated:
                break
        ep = Episode(
            seed=seed,
            rgb=np.stack(frames),
            actions=np.stack(actions) if actions else np.zeros((0, 2), np.float32),
            states={k: np.stack([s[k] for s in states]).astype(np.float32) for k in states[0]},
            attrs={"env": "langtable", "policy": cfg.policy, "task": cfg.task or "", "success": success,
                   "block_set": env.block_set, "block_names": list(env.block_names), "ood": cfg.ood,
                   "task_spec": info["task"], "noise_scale": cfg.noise_scale, "random_prob": cfg.random_prob,
                   "control_hz": 10},
        )
        timings = EpisodeTimings(total=time.perf_counter() - t0, render=env.scene.timers.render,
                                 physics=env.scene.timers.physics)
        return ep, timings


WORLD = LangTableWorld()
