"""Shipped default models: which world a task or an image belongs to, what ask / plan / eval /
collect use when --model, --policy, --out or --policy are omitted, and the shipped set itself."""

import json
import shutil
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from swmctl.errors import SwmctlError
from swmctl.model.actions import ActionStats
from swmctl.model.swm import SemanticWorldModel
from swmctl.planning.spec import load_task_spec, spec_questions
from swmctl.pretrained import (OOD_SUFFIX, PACKAGE_ROOT, default_world_model, policy_path, shipped, world_of_image,
                               world_of_task)

REPO = Path(__file__).resolve().parents[1]


def swmctl(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-m", "swmctl", *map(str, args)], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, cwd=cwd, timeout=300)


@pytest.fixture(scope="module")
def fake_root(tmp_path_factory):
    """A stand-in for the package's pretrained/ folder: tiny untrained models of both worlds and
    a base policy for push_red_moon_to_blue_cube only."""
    from test_policy_diffusion import tiny_policy

    root = tmp_path_factory.mktemp("pretrained")
    torch.manual_seed(0)
    for world, task, dim, lo, size, img in (("langtable", "reach_blue_cube", 2, 0.03, (180, 320), (90, 160)),
                                            ("ogbench", "reach_red", 5, 1.0, (224, 224), (112, 112))):
        qs = list(spec_questions(load_task_spec(world, task))) + ["Is the red moon touching the blue cube?"]
        m = SemanticWorldModel.build(qs, ActionStats.from_bounds(-lo, lo, dim=dim), world, size, image_size=img,
                                     max_actions=16, d_model=32, conv_channels=32, head_hidden=64)
        m.save(root / f"swm_{world}", {"note": "untrained, for tests"})
    tiny_policy().save(root / "policy_push_red_moon_to_blue_cube")
    return root


def test_the_world_of_a_task_and_of_an_image():
    assert world_of_task("push_red_moon_to_blue_cube") == "langtable"
    assert world_of_task("separate_green_star") == "langtable"
    assert world_of_task("reach_blue_cube") == "langtable"  # LangTable wins the one ambiguous form
    assert world_of_task("stack_blue_yellow") == "ogbench" and world_of_task("reach_red") == "ogbench"
    with pytest.raises(SwmctlError, match="unknown task 'fly_to_the_moon'"):
        world_of_task("fly_to_the_moon")
    assert world_of_image(180, 320) == "langtable" and world_of_image(224, 224) == "ogbench"
    with pytest.raises(SwmctlError, match="cannot tell the world from a 100x100 image"):
        world_of_image(100, 100)


def test_defaults_resolve_in_both_worlds_and_a_missing_policy_falls_back(fake_root, monkeypatch):
    from swmctl.planning.commands import eval_defaults

    monkeypatch.setenv("SWMCTL_PRETRAINED", str(fake_root))
    assert default_world_model("ogbench") == fake_root / "swm_ogbench"
    assert policy_path("push_red_moon_to_blue_cube") == fake_root / "policy_push_red_moon_to_blue_cube"
    assert policy_path("stack_blue_yellow") is None
    # neither given, a policy is shipped: it proposes, the world's model plans
    assert eval_defaults("push_red_moon_to_blue_cube", None, None, "mppi") == (
        fake_root / "swm_langtable", fake_root / "policy_push_red_moon_to_blue_cube")
    # no policy shipped: MPPI with the world model alone
    assert eval_defaults("stack_blue_yellow", None, None, "mppi") == (fake_root / "swm_ogbench", None)
    # the base policy alone, shipped or not
    assert eval_defaults("push_red_moon_to_blue_cube", None, None, "none") == (
        None, fake_root / "policy_push_red_moon_to_blue_cube")
    with pytest.raises(SwmctlError, match="no base policy is shipped for stack_blue_yellow"):
        eval_defaults("stack_blue_yellow", None, None, "none")
    # an explicit --model is not joined by a shipped policy the user did not ask for
    assert eval_defaults("push_red_moon_to_blue_cube", Path("m"), None, "mppi") == (Path("m"), None)
    assert [s.kind for s in shipped()] == ["world model", "world model", "base policy"]
    # --ood prefers the base trained in the OOD scene where one is shipped, else the task's own
    assert eval_defaults("push_red_moon_to_blue_cube", None, None, "mppi", ood=True)[1] == (
        fake_root / "policy_push_red_moon_to_blue_cube")
    from test_policy_diffusion import tiny_policy

    tiny_policy().save(fake_root / "policy_push_red_moon_to_blue_cube_ood")
    try:
        assert policy_path("push_red_moon_to_blue_cube", ood=True) == fake_root / "policy_push_red_moon_to_blue_cube_ood"
        assert eval_defaults("push_red_moon_to_blue_cube", None, None, "mppi", ood=True)[1] == (
            fake_root / "policy_push_red_moon_to_blue_cube_ood")
        assert eval_defaults("push_red_moon_to_blue_cube", None, None, "mppi")[1] == (
            fake_root / "policy_push_red_moon_to_blue_cube")
        ood = [s for s in shipped() if s.ood]
        assert [(s.task, s.world) for s in ood] == [("push_red_moon_to_blue_cube", "langtable")]
    finally:
        shutil.rmtree(fake_root / "policy_push_red_moon_to_blue_cube_ood")
    monkeypatch.setenv("SWMCTL_PRETRAINED", str(fake_root / "nothing"))
    with pytest.raises(SwmctlError, match="no world model is shipped for langtable"):
        eval_defaults("reach_blue_cube", None, None, "mppi")


def test_ask_plan_and_eval_run_without_model_or_policy(fake_root, tmp_path):
    env = {"SWMCTL_PRETRAINED": str(fake_root)}
    frame = np.asarray(Image.open(REPO / "docs" / "examples" / "langtable_frame.png"))
    assert frame.shape == (180, 320, 3)
    r = swmctl("ask", REPO / "docs/examples/langtable_frame.png", "--actions", REPO / "docs/examples/langtable_actions.npy",
               "Is the red moon touching the blue cube?", "--json", env=env)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["actions"] == 16 and "swm_langtable" in r.stderr
    r = swmctl("ask", REPO / "docs/examples/ogbench_frame.png", "Is the gripper touching the red cube?", env=env)
    assert r.returncode == 0 and "swm_ogbench" in r.stderr, r.stderr
    r = swmctl("ask", REPO / "docs/examples/ogbench_frame.png", "Is it red?", "--world", "langtable", env=env)
    assert r.returncode == 2 and "180x320" in r.stderr  # the LangTable model refuses an OGBench frame
    r = swmctl("plan", "--task", "reach_blue_cube", "--image", REPO / "docs/examples/langtable_frame.png",
               "--set", "iterations=1", "--set", "samples=4", "--set", "elites=2", "--out", tmp_path / "p.npy",
               "--json", env=env)
    assert r.returncode == 0, r.stderr
    assert np.load(tmp_path / "p.npy").shape == (16, 2)
    r = swmctl("eval", "--task", "push_red_moon_to_blue_cube", "--seeds", "6000", "--max-steps", "4",
               "--set", "iterations=1", "--videos", "0",
               "--no-progress", "--no-report", "--out", tmp_path / "ev", "--json", env=env)
    assert r.returncode == 0, r.stderr
    info = json.loads((tmp_path / "ev" / "eval_info.json").read_text())["config"]
    assert info["policy"].endswith("policy_push_red_moon_to_blue_cube") and info["model"].endswith("swm_langtable")
    assert "using the shipped base policy" in r.stderr and "using the shipped langtable world model" in r.stderr
    # with a base policy proposing, the default planner is gradient ascent from the best of 8 samples
    assert info["planner"] == "gradient" and info["proposals"] == 8
    assert "planner: gradient from the best of 8 base-policy samples (the default" in r.stderr
    # ... maximising the paper's objective, as measured best there; --objective logprob keeps the log
    # (an evaluation's identity leaves "prob" out: runs from before the field planned with it)
    assert info.get("objective", "prob") == "prob" and "objective: prob (the default for gradient" in r.stderr


def test_collect_has_a_default_out_and_policy(tmp_path):
    r = swmctl("collect", "--seeds", "0", "--max-steps", "3", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "data/langtable_play" in r.stderr
    manifest = json.loads((tmp_path / "data" / "langtable_play" / "manifest.json").read_text())
    assert manifest["config"]["policy"] == "play" and list(manifest["episodes"]) == ["0"]


def test_the_shipped_models_fit_and_load():
    """The package's own defaults (scripts/build_default_models.sh): both world models are there,
    all of it fits in 50 MB (six base policies of 6.5 MB each are most of it: each is what keeps its
    table row reproducible without 1.5-2 hours of training), and each one loads."""
    names = {p.name for p in PACKAGE_ROOT.iterdir() if p.is_dir()}
    assert {"swm_langtable", "swm_ogbench"} <= names
    size = sum(f.stat().st_size for f in PACKAGE_ROOT.rglob("*") if f.is_file())
    assert size <= 50e6
    for folder in sorted(PACKAGE_ROOT.glob("swm_*")):
        m = SemanticWorldModel.load(folder)
        assert m.world == folder.name[len("swm_"):]
        assert "Shipped as the default" in (folder / "README.md").read_text()
    from swmctl.policies.diffusion import DiffusionPolicy

    for folder in sorted(PACKAGE_ROOT.glob("policy_*")):
        # policy_<task>_ood: a base of the task trained in its OOD scene
        assert DiffusionPolicy.load(folder).config.task == folder.name[len("policy_"):].removesuffix(OOD_SUFFIX)
    from swmctl.avd.model import AVDModel

    for folder in sorted(PACKAGE_ROOT.glob("avd_*")):
        assert AVDModel.load(folder).config.world == folder.name[len("avd_"):]


def test_default_objective_is_the_papers_for_gradient_over_base_policies_unless_told():
    from swmctl.planning.commands import default_objective

    assert default_objective("gradient", 1, None, spec_sets_objective=False) == "prob"
    assert default_objective("gradient", 1, "logprob", spec_sets_objective=False) == "logprob"  # --objective wins
    assert default_objective("gradient", 1, None, spec_sets_objective=True) is None  # the spec chooses per subgoal
    assert default_objective("mppi", 1, None, spec_sets_objective=False) is None  # MPPI keeps the spec's (logprob)
    assert default_objective("gradient", 0, None, spec_sets_objective=False) is None
    assert default_objective("gradient", 2, None, spec_sets_objective=False) == "prob"  # one policy per subgoal


def test_default_planning_is_best_of_8_gradient_with_base_policies_else_mppi():
    """LangTable's default; OGBench picks the best of 16 unrefined (AUTO_WITH_POLICY)."""
    from swmctl.planning.commands import default_planning

    assert default_planning("auto", None, 1) == ("gradient", 8)
    assert default_planning("auto", None, 0) == ("mppi", 1)
    assert default_planning("auto", None, 2) == ("gradient", 8)  # one policy per subgoal, as the table's multi-step rows
    assert default_planning("gradient", None, 1) == ("gradient", 8)
    assert default_planning("gradient", 1, 1) == ("gradient", 1)  # the paper's setting, one flag away
    assert default_planning("mppi", None, 1) == ("mppi", 1)
    assert default_planning(None, None, 1) == (None, 1)  # the base policy alone
    assert default_planning("auto", None, 1, "ogbench") == ("select", 16)
    assert default_planning("auto", None, 0, "ogbench") == ("mppi", 1)
    assert default_planning("gradient", None, 1, "ogbench") == ("gradient", 8)  # a named planner stays
    assert default_planning("select", None, 1, "ogbench") == ("select", 16)
    assert default_planning("select", None, 1) == ("select", 8)  # not LangTable's own planner: 8
    assert default_planning("select", 4, 1, "ogbench") == ("select", 4)
