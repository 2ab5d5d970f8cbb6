"""Closed-loop evaluation: eval_info.json, resume, videos, intervals, and the plan/eval commands."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from swmctl.errors import SwmctlError
from swmctl.evaluation import EvalConfig, evaluate, wilson_interval
from swmctl.model.actions import ActionStats
from swmctl.model.swm import SemanticWorldModel
from swmctl.planning.spec import load_task_spec, spec_questions


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    torch.manual_seed(0)
    qs = list(spec_questions(load_task_spec("langtable", "reach_blue_cube")))
    m = SemanticWorldModel.build(qs, ActionStats.from_bounds(-0.03, 0.03, dim=2), "langtable", (180, 320),
                                 image_size=(90, 160), max_actions=16, d_model=32, conv_channels=32, head_hidden=64)
    path = tmp_path_factory.mktemp("swm") / "ck"
    m.save(path, {"note": "untrained, for tests"})
    return path


@pytest.fixture(scope="module")
def frame_png(tmp_path_factory):
    from swmctl.envs.langtable.env import LangTableEnv

    frame, _ = LangTableEnv(task="reach_blue_cube").reset(seed=6000)
    path = tmp_path_factory.mktemp("img") / "frame.png"
    Image.fromarray(frame).save(path)
    return path


def test_wilson_interval():
    lo, hi = wilson_interval(25, 50)
    assert lo == pytest.approx(0.3664, abs=1e-3) and hi == pytest.approx(0.6336, abs=1e-3)
    assert wilson_interval(0, 50)[0] == 0.0 and wilson_interval(50, 50)[1] == pytest.approx(1.0)
    assert 0 < wilson_interval(0, 50)[1] < 0.08


def _cfg(model, seeds=(6000, 6001), **kw):
    base = dict(world="langtable", task="reach_blue_cube", seeds=tuple(seeds), model=model and str(model), planner="mppi",
                planner_settings={"iterations": 1, "samples": 4, "elites": 2}, max_steps=8)
    return EvalConfig(**{**base, **kw})


def test_evaluate_writes_info_videos_and_resumes(tiny_model, tmp_path):
    out = tmp_path / "ev"
    seen = []
    info = evaluate(_cfg(tiny_model), out, videos=1, on_episode=lambda r, d, n: seen.append(r["seed"]))
    assert sorted(seen) == [6000, 6001]
    saved = json.loads((out / "eval_info.json").read_text())
    assert saved["aggregated"]["episodes"] == 2 and saved["aggregated"]["interval"] == "wilson"
    for rec in saved["per_episode"]:
        assert rec["steps"] <= 8 and isinstance(rec["success"], bool)
        assert rec["plans"] == -(-rec["steps"] // 4)  # replanned every 4 executed actions
    assert (out / "videos" / "seed_6000.mp4").stat().st_size > 1000
    assert not (out / "videos" / "seed_6001.mp4").exists()
    # resume: the finished episodes are skipped, one new seed is run
    seen.clear()
    info2 = evaluate(_cfg(tiny_model, seeds=(6000, 6001, 6002)), out, on_episode=lambda r, d, n: seen.append(r["seed"]))
    assert seen == [6002] and info2["aggregated"]["episodes"] == 3
    assert info2["per_episode"][:2] == info["per_episode"]
    with pytest.raises(SwmctlError, match="other settings"):
        evaluate(_cfg(tiny_model, planner="gradient", planner_settings={}), out)


def test_a_resume_with_other_weights_at_the_same_path_is_an_error(tiny_model, tmp_path):
    """The settings name the model by path; its weights' fingerprint catches a model replaced in
    place (retrained into the same folder, a new shipped model) before episodes get mixed."""
    import shutil

    from swmctl.evaluation.fingerprints import FILE

    model = tmp_path / "model"
    shutil.copytree(tiny_model, model)
    out = tmp_path / "ev"
    evaluate(_cfg(model, seeds=(6000,)), out)
    assert set(json.loads((out / FILE).read_text())) == {"model"}
    evaluate(_cfg(model, seeds=(6000, 6001)), out)  # same weights: resumes
    weights = model / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:-1] + bytes([weights.read_bytes()[-1] ^ 1]))
    with pytest.raises(SwmctlError, match="model weights changed"):
        evaluate(_cfg(model, seeds=(6000, 6001, 6002)), out)
    (out / FILE).unlink()  # a folder from before the fingerprints: cannot be checked, starts its record
    evaluate(_cfg(model, seeds=(6000, 6001)), out)
    assert (out / FILE).exists()


def test_a_resume_knows_the_model_by_its_weights_not_by_the_path(tiny_model, tmp_path, monkeypatch):
    """The same run named by a relative path, an absolute one or a copy resumes; other weights at
    another path are refused; other settings still are."""
    import shutil

    model = tmp_path / "runs" / "model"
    shutil.copytree(tiny_model, model)
    out = tmp_path / "ev"
    monkeypatch.chdir(tmp_path)
    evaluate(_cfg("runs/model", seeds=(6000,)), out)
    info = evaluate(_cfg(str(model), seeds=(6000, 6001)), out)  # absolute path, same weights
    assert info["aggregated"]["episodes"] == 2
    copy = tmp_path / "copy"
    shutil.copytree(model, copy)
    assert evaluate(_cfg(copy, seeds=(6000, 6001)), out)["aggregated"]["episodes"] == 2
    weights = copy / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:-1] + bytes([weights.read_bytes()[-1] ^ 1]))
    with pytest.raises(SwmctlError, match="model weights changed"):
        evaluate(_cfg(copy, seeds=(6000, 6001, 6002)), out)
    with pytest.raises(SwmctlError, match="other settings"):
        evaluate(_cfg(model, seeds=(6000,), execute=2), out)


def test_evaluate_in_two_worker_processes_matches_one(tiny_model, tmp_path):
    one = evaluate(_cfg(tiny_model), tmp_path / "one")
    two = evaluate(_cfg(tiny_model), tmp_path / "two", workers=2)
    strip = lambda info: [(r["seed"], r["success"], r["steps"]) for r in info["per_episode"]]  # noqa: E731
    assert strip(one) == strip(two)


def test_bad_eval_configs(tiny_model, tmp_path):
    with pytest.raises(SwmctlError, match="world model"):
        evaluate(_cfg(None), tmp_path / "a")
    with pytest.raises(SwmctlError):
        evaluate(_cfg(tiny_model, task="push_purple_cube_to_red_moon"), tmp_path / "b")  # OOD block, no --ood


def swmctl(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "swmctl", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def test_plan_command_writes_actions_and_reports_values(tiny_model, frame_png, tmp_path):
    out = tmp_path / "plan.npy"
    r = swmctl("plan", "--model", tiny_model, "--task", "reach_blue_cube", "--image", frame_png, "--out", out,
               "--set", "iterations=2", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    acts = np.load(out)
    assert acts.shape == (16, 2) and np.abs(acts).max() <= 0.03 + 1e-7
    assert rep["model_calls"] == 3 and rep["value_after"] <= rep["value_max"]
    np.save(tmp_path / "prop.npy", acts)
    r = swmctl("plan", "--model", tiny_model, "--task", "reach_blue_cube", "--image", frame_png, "--out", out,
               "--planner", "gradient", "--proposal", tmp_path / "prop.npy", "--set", "iterations=2")
    assert r.returncode == 0, r.stderr
    assert "value before" in r.stdout and "after" in r.stdout


def test_run_plan_is_a_library_call_that_returns_its_report(tiny_model, frame_png, tmp_path, capsys):
    from swmctl.planning.commands import PlanRequest, run_plan

    req = PlanRequest(task="reach_blue_cube", image=frame_png, model=tiny_model, out=tmp_path / "a.npy",
                      settings=["iterations=2"], seed=3, json_out=True)
    rep = run_plan(req)
    assert json.loads(capsys.readouterr().out) == rep  # what it prints is what it returns
    np.testing.assert_array_equal(np.load(tmp_path / "a.npy"), np.asarray(rep["actions"], np.float32))
    again = run_plan(dataclasses.replace(req, out=tmp_path / "b.npy"))
    assert again["actions"] == rep["actions"]  # the same seed plans the same chunk
    with pytest.raises(SwmctlError, match="--subgoal must be in 1..1"):
        run_plan(dataclasses.replace(req, subgoal=2))


@pytest.mark.parametrize("case, message", [
    ("small_image", "image is"), ("proposal_shape", "--proposal must have shape"), ("proposal_nan", "NaN"),
    ("separate", "draws its avoid blocks"), ("setting", "--set expects key=value"), ("no_model", "no such model"),
])
def test_plan_command_bad_input_is_one_line_exit_2(tiny_model, frame_png, tmp_path, case, message):
    args = ["plan", "--model", tiny_model, "--task", "reach_blue_cube", "--image", frame_png,
            "--out", tmp_path / "p.npy", "--planner", "gradient"]
    if case == "small_image":
        Image.new("RGB", (64, 64)).save(tmp_path / "small.png")
        args[args.index(frame_png)] = tmp_path / "small.png"
    elif case == "proposal_shape":
        np.save(tmp_path / "bad.npy", np.zeros((4, 2), np.float32))
        args += ["--proposal", tmp_path / "bad.npy"]
    elif case == "proposal_nan":
        np.save(tmp_path / "bad.npy", np.full((16, 2), np.nan, np.float32))
        args += ["--proposal", tmp_path / "bad.npy"]
    elif case == "separate":
        args[args.index("reach_blue_cube")] = "separate_green_star"
    elif case == "setting":
        args += ["--set", "iterations"]
    elif case == "no_model":
        args[args.index(tiny_model)] = tmp_path / "nothing"
    r = swmctl(*args)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], r.stderr


def test_eval_command_prints_a_table_and_json(tiny_model, tmp_path):
    out = tmp_path / "ev"
    r = swmctl("eval", "--task", "reach_blue_cube", "--model", tiny_model, "--seeds", "6000", "--max-steps", "4",
               "--set", "iterations=1", "--set", "samples=4", "--set", "elites=2", "--out", out, "--videos", "0",
               "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "Wilson" in r.stdout and "reach_blue_cube" in r.stdout
    r = swmctl("eval", "--task", "reach_blue_cube", "--model", tiny_model, "--seeds", "6000", "--max-steps", "4",
               "--set", "iterations=1", "--set", "samples=4", "--set", "elites=2", "--out", out, "--videos", "0",
               "--no-progress", "--json")
    agg = json.loads(r.stdout)
    assert agg["episodes"] == 1 and agg["interval"] == "wilson"
    r = swmctl("eval", "--task", "reach_blue_cube", "--model", tiny_model, "--seeds", "9-3", "--out", out)
    assert r.returncode == 2 and "seed" in r.stderr


def test_base_policy_alone_and_refined_by_gradient_planning(tiny_model, tmp_path):
    from test_policy_diffusion import TASK, tiny_policy

    tiny_policy().save(tmp_path / "policy")
    alone = evaluate(_cfg(None, task=TASK, planner=None, planner_settings={}, policy=str(tmp_path / "policy")),
                     tmp_path / "alone")
    rec = alone["per_episode"][0]
    assert rec["plans"] == 0 and rec["steps"] == 8
    refined = evaluate(_cfg(tiny_model, task=TASK, planner="gradient", planner_settings={"iterations": 2},
                            policy=str(tmp_path / "policy")), tmp_path / "refined")
    rec = refined["per_episode"][0]
    assert rec["plans"] == 2 and rec["mean_value_gain"] is not None and rec["mean_value_gain"] >= 0
    with pytest.raises(SwmctlError, match="no such policy"):
        evaluate(_cfg(None, task=TASK, planner=None, planner_settings={}, policy=str(tmp_path / "nope")),
                 tmp_path / "x")


def test_ogbench_stacking_runs_two_subgoals_in_the_closed_loop(tmp_path):
    qs = list(spec_questions(load_task_spec("ogbench", "stack_blue_yellow")))
    torch.manual_seed(0)
    m = SemanticWorldModel.build(qs, ActionStats.from_bounds(-1, 1, dim=5), "ogbench", (224, 224),
                                 image_size=(112, 112), max_actions=16, d_model=32, conv_channels=32, head_hidden=64)
    m.save(tmp_path / "og", {})
    cfg = EvalConfig(world="ogbench", task="stack_blue_yellow", seeds=(6000,), model=str(tmp_path / "og"),
                     planner="mppi", planner_settings={"iterations": 1, "samples": 4, "elites": 2}, max_steps=8)
    rec = evaluate(cfg, tmp_path / "ev")["per_episode"][0]
    assert rec["steps"] == 8 and rec["plans"] == 2 and rec["subgoal_reached"] in (0, 1)


def test_bench_speed_times_the_planners_and_batched_equals_naive(tiny_model):
    from swmctl.planning.bench import bench_speed

    m = SemanticWorldModel.load(tiny_model)
    res = bench_speed(m, "langtable", "reach_blue_cube", repeats=1)
    assert set(res["planners"]) == {"mppi", "gradient", "avd"}
    assert res["planners"]["avd"]["settings"] == {"iterations": 10, "samples": 16}
    assert res["planners"]["avd"]["median_s"] > 0
    assert res["planners"]["mppi"]["model_calls"] == 10  # image encoding + 8 iterations + final mean
    assert res["planners"]["gradient"]["model_calls"] == 13  # encoding + proposal + 10 steps + last step
    sc = res["scoring"]
    assert sc["rows"] == 16 * 2 * 2 and sc["max_abs_diff"] < 1e-5 and sc["speedup"] > 1
    av = res["avd_iteration"]
    assert av["candidates"] == 16 and av["max_abs_diff"] < 1e-5 and av["predict_s"] > 0 and av["value_batched_s"] > 0


def test_eval_takes_one_policy_per_subgoal_of_a_multistep_task(tiny_model, tmp_path, monkeypatch, capsys):
    from test_policy_diffusion import tiny_policy

    from swmctl.cli import main

    ms = "push_red_pentagon_to_blue_moon_then_yellow_pentagon_to_red_moon"
    for i in (0, 1):
        tiny_policy(seed=i).save(tmp_path / f"p{i}")
    base = ["swmctl", "eval", "--task", ms, "--model", str(tiny_model), "--planner", "none", "--seeds", "6000",
            "--max-steps", "8", "--videos", "0", "--no-progress", "--no-report"]
    monkeypatch.setattr(sys, "argv", [*base, "--policy", str(tmp_path / "p0"), "--policy", str(tmp_path / "p1"),
                                      "--out", str(tmp_path / "ev")])
    main()
    saved = json.loads((tmp_path / "ev" / "eval_config.json").read_text())
    assert saved["subgoal_policies"] == [str(tmp_path / "p0"), str(tmp_path / "p1")] and saved["policy"] is None
    assert "policy" in capsys.readouterr().out
    # the default planner with base policies: gradient from the best of 8 samples of the subgoal's policy
    monkeypatch.setattr(sys, "argv", [*base, "--planner", "auto", "--policy", str(tmp_path / "p0"), "--policy",
                                      str(tmp_path / "p1"), "--set", "iterations=1", "--out", str(tmp_path / "ev8")])
    main()
    saved = json.loads((tmp_path / "ev8" / "eval_config.json").read_text())
    assert (saved["planner"], saved["proposals"], saved.get("objective", "prob")) == ("gradient", 8, "prob")
    assert "best of 8" in capsys.readouterr().err
    for extra, msg in ((["--policy", str(tmp_path / "p0"), "--policy", str(tmp_path / "p1"), "--policy",
                         str(tmp_path / "p0")], "2 subgoal"),
                       (["--policy", str(tmp_path / "p0"), "--policy", str(tmp_path / "p1"), "--planner", "idql"],
                        "one --policy")):
        monkeypatch.setattr(sys, "argv", [*base, *extra, "--out", str(tmp_path / "bad")])
        with pytest.raises(SystemExit) as e:
            main()
        assert e.value.code == 2 and msg in capsys.readouterr().err


def test_objective_is_checked_and_old_evaluations_resume_as_prob(tiny_model):
    with pytest.raises(SwmctlError, match="unknown objective"):
        _cfg(tiny_model, objective="likelihood").check()
    # evaluations written before the field existed planned with the paper's value: same identity
    assert "objective" not in _cfg(tiny_model, objective="prob").identity()
    assert _cfg(tiny_model).identity()["objective"] is None  # each subgoal's spec
    assert _cfg(tiny_model, objective="logprob").identity()["objective"] == "logprob"
    assert _cfg(tiny_model).identity() != _cfg(tiny_model, objective="prob").identity()



def test_failures_distance_to_go_is_tracked_per_subgoal_and_summarised():
    from swmctl.evaluation.runner import ToGo, to_go_summary

    t = ToGo.start({"subgoal_to_go": 0.10, "subgoal_index": 0})
    for d, i in [(0.06, 0), (0.08, 0), (0.0, 1), (0.05, 1), (0.03, 1), (0.04, 1)]:
        t.update({"subgoal_to_go": d, "subgoal_index": i})
    # the second subgoal starts where the first left the scene (0.0 on its first step)
    assert t.record() == {"subgoal": 1, "start": 0.0, "best": 0.0, "final": 0.04}
    assert not ToGo.start({}).tracked  # worlds without the field (OGBench) record nothing
    recs = [{"success": False, "to_go_m": {"start": 0.1, "best": 0.005, "final": 0.02}},
            {"success": False, "to_go_m": {"start": 0.1, "best": 0.05, "final": 0.12}},
            {"success": False, "to_go_m": {"start": 0.1, "best": 0.03, "final": 0.04}},
            {"success": True, "to_go_m": {"start": 0.1, "best": 0.0, "final": 0.0}}]
    assert to_go_summary(recs) == {"failures": 3, "median_best_m": 0.03, "median_final_m": 0.04,
                                   "near_misses": 1, "ended_farther": 1}
    assert to_go_summary(recs[3:]) == {}


def test_subgoal_line_says_the_switching_in_words():
    from swmctl.planning.commands import subgoal_line

    a = {"first_subgoal_done": 30, "subgoal_switches": 28, "premature_switches": 2}
    assert subgoal_line(a) == "  subgoals: the first truly done in 30 episodes; 28 switches, 2 premature"
    line = subgoal_line({**a, "missed_switches": 4, "median_switch_delay_steps": 8.0})
    assert line.endswith("2 premature, 4 missed (done, never left); median delay 8 steps after the env's completion")
    assert "median delay - steps" in subgoal_line({**a, "missed_switches": 0, "median_switch_delay_steps": None})
    line = subgoal_line({**a, "missed_switches": 4, "missed_at_a_decision": 1, "median_switch_delay_steps": 8.0})
    assert "4 missed (done, never left, 1 of them done at a decision)" in line


def test_whole_time_per_chunk_is_summarised_over_the_records_that_have_it(tiny_model):
    from swmctl.evaluation.runner import summarize

    recs = [{"seed": 1, "success": True, "steps": 8, "plans": 2, "plan_s": 0.2, "wall_s": 1.0, "decisions": 2,
             "act_s": 0.5},
            {"seed": 2, "success": False, "steps": 8, "plans": 2, "plan_s": 0.2, "wall_s": 1.0},  # written before
            {"seed": 3, "success": False, "steps": 8, "plans": 0, "plan_s": 0.0, "wall_s": 1.0, "decisions": 2,
             "act_s": 0.3}]
    agg = summarize(_cfg(tiny_model), recs, 1.0)["aggregated"]
    assert agg["plan_s_per_chunk"] == pytest.approx(0.1) and agg["decide_s_per_chunk"] == pytest.approx(0.2)
    assert summarize(_cfg(tiny_model), recs[1:2], 1.0)["aggregated"]["decide_s_per_chunk"] is None


def test_eval_records_the_distance_to_go_and_rejects_a_torn_one(tiny_model, tmp_path):
    out = tmp_path / "ev"
    info = evaluate(_cfg(tiny_model, seeds=(6000,)), out)
    rec = info["per_episode"][0]
    assert rec["to_go_m"]["start"] > 0 and rec["to_go_m"]["best"] <= rec["to_go_m"]["start"]
    if not rec["success"]:
        assert info["aggregated"]["failures_to_go"]["failures"] == 1
    path = out / "episodes" / "seed_6000.json"
    path.write_text(json.dumps({**rec, "to_go_m": {"start": 0.1, "best": -1, "final": 0.0}}))
    with pytest.raises(SwmctlError, match="to_go_m"):
        evaluate(_cfg(tiny_model, seeds=(6000,)), out)
    # the per-chunk timing: optional (older records lack it), checked when present
    assert rec["decisions"] >= 1 and rec["act_s"] > 0
    path.write_text(json.dumps({**rec, "act_s": "slow"}))
    with pytest.raises(SwmctlError, match="act_s"):
        evaluate(_cfg(tiny_model, seeds=(6000,)), out)
    path.write_text(json.dumps({k: v for k, v in rec.items() if k not in ("decisions", "act_s")}))
    assert evaluate(_cfg(tiny_model, seeds=(6000,)), out)["aggregated"]["decide_s_per_chunk"] is None


def test_a_multistep_records_step_lists_are_checked_on_resume(tmp_path):
    from swmctl.evaluation.records import load_episode_record

    rec = {"seed": 7, "success": False, "steps": 120, "plans": 30, "plan_s": 1.0, "wall_s": 9.0,
           "subgoal_switch_steps": [40], "true_subgoal_at_switch": [1], "true_subgoal_done_steps": [36]}
    path = tmp_path / "seed_7.json"
    path.write_text(json.dumps(rec))
    assert load_episode_record(path)["true_subgoal_done_steps"] == [36]
    for bad in ([-1], "36", [3.5], [True]):
        path.write_text(json.dumps({**rec, "true_subgoal_done_steps": bad}))
        with pytest.raises(SwmctlError, match="true_subgoal_done_steps"):
            load_episode_record(path)
    path.write_text(json.dumps({k: v for k, v in rec.items() if k != "true_subgoal_done_steps"}))
    assert "true_subgoal_done_steps" not in load_episode_record(path)  # older records lack it


def test_done_threshold_overrides_every_subgoal_and_is_checked(tiny_model, tmp_path):
    spec = load_task_spec("langtable", "push_red_pentagon_to_blue_moon_then_yellow_pentagon_to_red_moon")
    assert [g.done_threshold for g in spec.subgoals] == [0.9, 0.9]
    lowered = spec.with_done_threshold(0.5)
    assert [g.done_threshold for g in lowered.subgoals] == [0.5, 0.5]
    assert lowered.subgoals[0].terms == spec.subgoals[0].terms and spec.with_done_threshold(None) is spec
    p = np.array([0.6, 0.0])  # p(touching) 0.6: done at 0.5, not at the paper's 0.9
    assert lowered.subgoals[0].is_done(p) and not spec.subgoals[0].is_done(p)
    assert "done_threshold" not in _cfg(tiny_model).identity()  # old evaluations still resume
    assert _cfg(tiny_model, done_threshold=0.5).identity()["done_threshold"] == 0.5
    with pytest.raises(SwmctlError, match="done-threshold"):
        evaluate(_cfg(tiny_model, done_threshold=1.5), tmp_path / "bad")


@pytest.mark.skipif(not __import__("importlib").util.find_spec("ogbench"), reason="ogbench is not installed")
def test_ogbench_default_planner_with_a_base_policy_is_the_best_of_16_unrefined(tmp_path):
    """OGBench's --planner auto over a base policy: select from 16 samples (gradient ascent there
    trades the base's successes for chunks the model overrates, docs/base-policy.md)."""
    from swmctl.pretrained import default_world_model, policy_path

    pol, model = policy_path("stack_blue_yellow"), default_world_model("ogbench")
    r = subprocess.run([sys.executable, "-m", "swmctl", "eval", "--task", "stack_blue_yellow", "--policy", str(pol),
                        "--model", str(model), "--seeds", "6000", "--max-steps", "8", "--videos", "0", "--no-progress",
                        "--no-report", "--out", str(tmp_path / "ev")], capture_output=True, text=True, timeout=300,
                       env={**__import__("os").environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr
    saved = json.loads((tmp_path / "ev" / "eval_config.json").read_text())
    assert (saved["planner"], saved["proposals"]) == ("select", 16)
    assert "planner: select from the best of 16 base-policy samples (the default" in r.stderr
    rec = json.loads(next((tmp_path / "ev" / "episodes").glob("*.json")).read_text())
    # 8 steps = 2 plans; stacking's subgoal progress is recorded, as for LangTable's multi-step tasks
    assert rec["plans"] == 2 and len(rec["true_subgoal_at_switch"]) == len(rec["subgoal_switch_steps"])
    assert rec["true_subgoals_done"] in (0, 1, 2)
