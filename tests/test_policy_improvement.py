"""The policy-improvement table command: resume without recomputing, --dry-run, MPPI's first
candidates, and multi-step subgoal (and proposer) switching in the closed loop."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from repo_scripts import load_repo_script
from test_idql import TINY_IDQL
from test_planning import IMAGE, GO_RIGHT, StubModel, value_fn
from test_policy_diffusion import TINY_RUN, tiny_policy

from swmctl.avd.config import AVDConfig
from swmctl.avd.model import AVDModel
from swmctl.evaluation import EvalConfig, evaluate
from swmctl.errors import SwmctlError
from swmctl.evaluation import improvement as im
from swmctl.model.actions import ActionStats
from swmctl.model.swm import SemanticWorldModel
from swmctl.planning import get_planner
from swmctl.planning.agent import PlanningAgent, SubgoalProposers
from swmctl.planning.spec import Subgoal, TaskSpec, Term, load_task_spec, spec_questions

PUSH = "push_green_cube_to_blue_moon"
MS1 = "push_red_pentagon_to_blue_moon_then_yellow_pentagon_to_red_moon"
SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "policy_improvement.py"


def load_script():
    return load_repo_script("benchmarks/policy_improvement.py")


@pytest.fixture(scope="module")
def lt_model(tmp_path_factory):
    torch.manual_seed(0)
    qs = sorted({q for t in (PUSH, MS1) for q in spec_questions(load_task_spec("langtable", t))})
    m = SemanticWorldModel.build(qs, ActionStats.from_bounds(-0.03, 0.03, dim=2), "langtable", (180, 320),
                                 image_size=(90, 160), max_actions=16, d_model=32, conv_channels=32, head_hidden=64)
    path = tmp_path_factory.mktemp("swm") / "lt"
    m.save(path, {"note": "untrained, for tests"})
    return path


def tiny_config(root, model, avd_run, **kw):
    """One push row, every column, a few short episodes and two training steps per trainer."""
    base = dict(root=root, models={"langtable": str(model)}, rows=(PUSH,), seeds=(6000,), demos=(0, 1, 2),
                suboptimal=(3, 4), collect_max_steps=40, eval_max_steps=4,
                policy_train={**TINY_RUN, "max_steps": 2, "eval_every": 2, "threads": 1},
                idql_train={**TINY_IDQL, "max_steps": 2, "eval_every": 2, "threads": 1},
                planner_overrides={"iterations": 1}, idql_settings={"samples": 2},
                avd_settings={"iterations": 1, "samples": 2, "elites": 1, "strips": 1}, avd_proposals=2,
                avd_runs={"langtable": str(avd_run)}, workers=1, videos=0, progress=False)
    return im.TableConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def avd_run(tmp_path_factory):
    torch.manual_seed(0)
    tiny = {"chunk": 16, "channels": [8, 8, 16], "blocks": 1, "groups": 4, "embed_dim": 16, "num_inference_steps": 1}
    path = tmp_path_factory.mktemp("avd") / "run"
    AVDModel.build(AVDConfig.from_dict({**AVDConfig().to_dict(), **tiny})).save(path)
    return path


# (a) --------------------------------------------------------------------------------------------------
def test_table_resumes_without_redoing_finished_cells(lt_model, avd_run, tmp_path, monkeypatch):
    root = tmp_path / "table"
    cfg = tiny_config(root, lt_model, avd_run)
    table = im.run_table(cfg, say=lambda s: None)
    cells = table["rows"][0]["cells"]
    assert set(cells) == {"base", "idql", "avd", "swm"}
    for column, cell in cells.items():
        assert cell["status"] == "done", (column, cell)
        assert cell["episodes"] == 1 and 0 <= cell["pc_success"] <= 100 and len(cell["ci95"]) == 2
    assert cells["swm"]["plan_s_per_chunk"] > 0 and cells["avd"]["plan_s_per_chunk"] > 0
    assert cells["base"]["plan_s_per_chunk"] is None
    # every other column is paired with the base on the same seeds
    assert "vs_base" not in cells["base"]
    for column in ("idql", "avd", "swm"):
        vs = cells[column]["vs_base"]
        assert vs["only"] - vs["only_base"] == cells[column]["successes"] - cells["base"]["successes"]
        assert 0 < vs["p_value"] <= 1
    # the whole time per chunk: at least the planner's; IDQL (no planner) and the base have it too
    assert all(c["decide_s_per_chunk"] > 0 for c in cells.values())
    assert cells["swm"]["decide_s_per_chunk"] >= cells["swm"]["plan_s_per_chunk"]
    assert table["rows"][0]["base_policies"][0]["steps"] == 2
    assert table["swm_planner"]["settings"]["langtable"] == {"iterations": 1, "lr": 0.02, "clip": 1.0}
    assert table["cells"] == {"done": 8}  # 2 collections, base policy, IDQL, 4 evaluations (AVD given)
    by_stage, by_column = table["work_s_by_stage"], table["work_s_by_column"]
    assert set(by_stage) == {"collect", "train", "eval"} and all(v > 0 for v in by_stage.values())
    assert sum(by_stage.values()) == pytest.approx(table["work_s"], abs=0.2)
    assert set(by_column) == {"base", "idql", "avd", "swm"} and sum(by_column.values()) == pytest.approx(by_stage["eval"], abs=0.2)
    md, js = (root / "table.md").read_text(), (root / "table.json").read_text()
    assert f"| {PUSH} | 2 (" in md and ("1/1" in md or "0/1" in md)
    assert md.startswith("# Policy improvement: success over 1 seeds (6000), episodes of 4 steps\n")
    assert "SWM planner: gradient, 1 proposal(s); langtable: iterations=1, lr=0.02, clip=1.0\n" in md
    assert "ogbench:" not in md  # no OGBench row: its planner settings are not in the table
    markers = sorted(root.glob("cells/**/*.json"))
    mtimes = {p: p.stat().st_mtime_ns for p in markers}

    def recomputed(*a, **k):
        raise AssertionError("a finished cell was run again")

    for name in ("collect", "train_policy", "train_idql", "train_avd", "evaluate"):
        monkeypatch.setattr(im.plan, name, recomputed)  # where the cells' work calls them
    again = im.run_table(cfg, say=lambda s: None)
    assert again == table
    assert (root / "table.md").read_text() == md and (root / "table.json").read_text() == js
    assert {p: p.stat().st_mtime_ns for p in sorted(root.glob("cells/**/*.json"))} == mtimes
    # more seeds: only the evaluations are to do again (they resume per episode), not the data or training
    plan = im.Plan(tiny_config(root, lt_model, avd_run, seeds=(6000, 6001)))
    states = {c: im.cell_state(plan, im.Markers(plan.root), c)[0] for c in plan.cells}
    assert {c for c, s in states.items() if s != "done"} == {f"eval/{PUSH}/{c}" for c in ("base", "idql", "avd", "swm")}
    first = im.Plan(cfg).cells
    assert all(plan.cells[c].out == first[c].out for c in first)  # ... into the same folders
    other = im.Plan(tiny_config(root, lt_model, avd_run, planner_overrides={"iterations": 2})).cells
    swm, base = f"eval/{PUSH}/swm", f"eval/{PUSH}/base"
    assert other[swm].out != first[swm].out and other[base].out == first[base].out  # new settings: a new folder


def test_a_row_whose_base_policy_is_missing_is_reported_not_crashed_on(lt_model, avd_run, tmp_path):
    cfg = tiny_config(tmp_path / "t", lt_model, avd_run, rows=("MS1",), columns=("base", "swm"), stages=("eval",))
    table = im.run_table(cfg, say=lambda s: None)
    row = table["rows"][0]
    assert [p["status"] for p in row["base_policies"]] == ["missing", "missing"]
    for cell in row["cells"].values():
        assert cell["status"] == "blocked" and cell["missing"] == "base policy missing"
    assert "base policy missing" in (tmp_path / "t" / "table.md").read_text()


def test_objective_reaches_the_swm_cells_only(lt_model, avd_run, tmp_path, capsys):
    """--objective is the SWM column's planning value: its cells get it (and their own folders),
    the base cells do not; an unknown objective is a one-line usage error."""
    cfg = dict(rows=(PUSH,), columns=("base", "swm"))
    plans = {o: im.Plan(tiny_config(tmp_path / "t", lt_model, avd_run, objective=o, **cfg)) for o in (None, "prob")}
    swm, base = f"eval/{PUSH}/swm", f"eval/{PUSH}/base"
    assert plans[None].cells[swm].out != plans["prob"].cells[swm].out
    assert plans[None].cells[base].out == plans["prob"].cells[base].out
    kw, _ = plans["prob"].agent(im.select_rows((PUSH,))[0], "swm")
    assert kw["objective"] == "prob"
    assert load_script().config_from_args(load_script().parser().parse_args(
        ["--root", str(tmp_path / "t"), "--objective", "prob"])).objective == "prob"
    with pytest.raises(SystemExit) as e:
        load_script().main(["--root", str(tmp_path / "t"), "--objective", "best", "--dry-run"])
    assert e.value.code == 2 and "--objective" in capsys.readouterr().err


def test_shipped_names_the_packaged_checkpoints_and_a_missing_one_is_one_line(tmp_path, capsys, monkeypatch):
    """'shipped' for --model-WORLD / --avd-WORLD resolves to swmctl/pretrained/; a world without a
    shipped AVD is a one-line usage error, not a training run."""
    from swmctl import pretrained

    mod = load_script()
    args = ["--root", str(tmp_path / "t"), "--model-ogbench", "shipped", "--avd-ogbench", "shipped"]
    cfg = mod.config_from_args(mod.parser().parse_args(args))
    assert cfg.avd_runs == {"ogbench": str(pretrained.avd_path("ogbench"))}
    assert Path(cfg.models["ogbench"]) == pretrained.world_model_path("ogbench").resolve()
    # a pretrained folder without a LangTable AVD (the package ships one since 2026-12-24)
    monkeypatch.setenv("SWMCTL_PRETRAINED", str(tmp_path / "empty"))
    assert pretrained.avd_path("langtable") is None
    assert mod.main(["--root", str(tmp_path / "t"), "--avd-langtable", "shipped", "--dry-run"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--avd-langtable shipped" in err


def test_policy_run_shipped_takes_the_packaged_bases_of_the_table_tasks(tmp_path, capsys, monkeypatch):
    """--policy-run TASK=shipped resolves to swmctl/pretrained/policy_TASK; a bare 'shipped' takes
    every packaged base whose task is a table row (not a base of another task) and the OOD rows'
    own bases (policy_TASK_ood), an explicit TASK=RUN wins, and a task with no packaged base is a
    one-line error."""
    pre = tmp_path / "pretrained"
    # the second is no row of the table; the third is the OOD row stack_red_green_ood's base
    for task in ("stack_blue_green", "push_red_moon_to_blue_cube", "stack_red_green_ood"):
        (pre / f"policy_{task}").mkdir(parents=True)
        (pre / f"policy_{task}" / "config.json").write_text("{}")
        (pre / f"policy_{task}" / "model.safetensors").write_bytes(b"")
    monkeypatch.setenv("SWMCTL_PRETRAINED", str(pre))
    mod = load_script()
    assert mod.policy_runs(["shipped"]) == {"stack_blue_green": str(pre / "policy_stack_blue_green"),
                                            "stack_red_green_ood": str(pre / "policy_stack_red_green_ood")}
    assert mod.policy_runs(["stack_red_green_ood=shipped"]) == {"stack_red_green_ood": str(pre / "policy_stack_red_green_ood")}
    with pytest.raises(SwmctlError, match="no base policy is shipped for stack_blue_yellow_ood"):
        mod.policy_runs(["stack_blue_yellow_ood=shipped"])
    assert mod.policy_runs(["stack_blue_green=shipped"]) == {"stack_blue_green": str(pre / "policy_stack_blue_green")}
    own = tmp_path / "own_run"
    assert mod.policy_runs(["shipped", f"stack_blue_green={own}"]) == {
        "stack_blue_green": str(own), "stack_red_green_ood": str(pre / "policy_stack_red_green_ood")}
    assert mod.main(["--root", str(tmp_path / "t"), "--policy-run", "stack_yellow_red=shipped", "--dry-run"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no base policy is shipped for stack_yellow_red" in err
    assert mod.main(["--root", str(tmp_path / "t"), "--rows", "stack_blue_green", "--policy-run", "shipped",
                     "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "train/base/stack_blue_green" not in out and "eval/stack_blue_green/base" in out
    assert mod.main(["--root", str(tmp_path / "t"), "--rows", "stack_ood", "--policy-run", "shipped", "--dry-run"]) == 0
    out = capsys.readouterr().out  # the packaged OOD base stands in for its row's training, the other row trains its own
    assert "train/base/stack_red_green_ood" not in out and "train/base/stack_blue_yellow_ood" in out


def test_undo_threshold_reaches_the_cells_that_switch_subgoals(lt_model, avd_run, tmp_path, capsys):
    """--undo-threshold sets the agent's going back on the multi-step rows (base and SWM) and the
    stacking rows' SWM cells (their base acts without a world model); push cells keep theirs."""
    cfg = dict(rows=(PUSH, "MS1", "stack_blue_yellow"), columns=("base", "swm"),
               models={"langtable": str(lt_model), "ogbench": str(lt_model)})
    plans = {t: im.Plan(tiny_config(tmp_path / "t", lt_model, avd_run, undo_threshold=t, **cfg)) for t in (None, 0.1)}
    for cell in ("eval/MS1/swm", "eval/MS1/base", "eval/stack_blue_yellow/swm"):
        assert plans[None].cells[cell].out != plans[0.1].cells[cell].out
        assert plans[0.1].cells[cell].key["eval"]["undo_threshold"] == 0.1
    for cell in (f"eval/{PUSH}/swm", f"eval/{PUSH}/base", "eval/stack_blue_yellow/base"):
        assert plans[None].cells[cell].out == plans[0.1].cells[cell].out
    args = ["--root", str(tmp_path / "t"), "--undo-threshold", "0.1"]
    assert load_script().config_from_args(load_script().parser().parse_args(args)).undo_threshold == 0.1
    assert load_script().main(["--root", str(tmp_path / "t"), "--undo-threshold", "0.95", "--done-threshold",
                               "0.5", "--dry-run"]) == 2
    assert "--undo-threshold" in capsys.readouterr().err


def test_done_threshold_reaches_the_cells_that_switch_subgoals(lt_model, avd_run, tmp_path, capsys):
    """--done-threshold sets the completion test of the multi-step rows (base and SWM cells, their
    own folders) and of the stacking rows' SWM cells; the push rows never test completion and a
    stacking base acts without a world model, so they keep their cells; a bad value is one line."""
    cfg = dict(rows=(PUSH, "MS1", "stack_blue_yellow"), columns=("base", "swm"),
               models={"langtable": str(lt_model), "ogbench": str(lt_model)})
    plans = {t: im.Plan(tiny_config(tmp_path / "t", lt_model, avd_run, done_threshold=t, **cfg)) for t in (None, 0.5)}
    for cell in ("eval/MS1/swm", "eval/MS1/base", "eval/stack_blue_yellow/swm"):
        assert plans[None].cells[cell].out != plans[0.5].cells[cell].out
        assert plans[0.5].cells[cell].key["eval"]["done_threshold"] == 0.5
    for cell in (f"eval/{PUSH}/swm", f"eval/{PUSH}/base", "eval/stack_blue_yellow/base"):
        assert plans[None].cells[cell].out == plans[0.5].cells[cell].out
    args = ["--root", str(tmp_path / "t"), "--done-threshold", "0.5"]
    assert load_script().config_from_args(load_script().parser().parse_args(args)).done_threshold == 0.5
    assert load_script().main(["--root", str(tmp_path / "t"), "--done-threshold", "1.5", "--dry-run"]) == 2
    assert "--done-threshold" in capsys.readouterr().err


def test_two_lanes_on_one_root_run_every_cell_once(lt_model, tmp_path):
    """The same command twice on one root (two lanes) while a third holder keeps one cell: both
    lanes skip it, do the other row, wait, and once it is let go one of them does it; between
    them every cell runs exactly once."""
    import subprocess
    import sys
    import time

    import yaml

    from swmctl.utils.lock import LOCK_NAME, FolderLock

    root, other = tmp_path / "table", "push_red_moon_to_green_star"
    (tmp_path / "pol.yaml").write_text(yaml.safe_dump({**TINY_RUN, "max_steps": 2, "eval_every": 2, "threads": 1}))
    cmd = [sys.executable, str(SCRIPT), "--root", str(root), "--model-langtable", str(lt_model),
           "--rows", f"{PUSH},{other}", "--columns", "base", "--seeds", "6000", "--demos", "0-2",
           "--collect-max-steps", "40", "--eval-max-steps", "4", "--policy-config", str(tmp_path / "pol.yaml"),
           "--workers", "1", "--videos", "0", "--no-progress", "--poll", "0.2"]
    held = FolderLock(root / "data" / "langtable" / f"{PUSH}_expert").acquire()  # the first row's first cell
    lanes = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    deadline = time.time() + 300
    while not (root / "cells" / "eval" / other / "base.json").exists():  # the other row, done around the held cell
        assert all(p.poll() is None for p in lanes) and time.time() < deadline, [p.communicate() for p in lanes]
        time.sleep(0.1)
    dry = subprocess.run([*cmd, "--dry-run"], capture_output=True, text=True).stdout
    assert f"running  collect/langtable/{PUSH}_expert" in dry and f"another lane: pid {os.getpid()}" in dry, dry
    assert f"blocked  train/base/{PUSH}" in dry
    held.release()
    outs = [p.communicate(timeout=600) for p in lanes]
    assert all(p.returncode == 0 for p in lanes), [e for _, e in outs]
    ran = [{line.split(": ")[0].split("] ")[1] for line in out.splitlines()
            if line.startswith("[") and "running in another lane" not in line} for out, _ in outs]
    cells = {c for t in (PUSH, other) for c in (f"collect/langtable/{t}_expert", f"train/base/{t}", f"eval/{t}/base")}
    assert ran[0] | ran[1] == cells and not ran[0] & ran[1], ran
    assert f"running in another lane (pid {os.getpid()})" in outs[0][0] + outs[1][0]
    assert json.loads((root / "table.json").read_text())["cells"] == {"done": 6}
    assert not list(root.rglob(LOCK_NAME))


# (d) --------------------------------------------------------------------------------------------------
def test_dry_run_lists_the_cells_and_runs_nothing(lt_model, tmp_path, capsys):
    root = tmp_path / "never"
    assert load_script().main(["--root", str(root), "--model-langtable", str(lt_model), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert not root.exists()
    for cell in (f"collect/langtable/{PUSH}_expert", f"train/base/{PUSH}", f"eval/{PUSH}/base", f"eval/{PUSH}/swm",
                 f"train/idql/{PUSH}", "train/avd/langtable", "eval/MS1/swm", "eval/push_blue_star_to_red_cube_ood/avd",
                 "collect/ogbench/stack_blue_yellow_ood_expert", "eval/stack_yellow_red/idql"):
        assert cell in out
    assert "to do" in out and "blocked" in out
    assert "eval/stack_blue_yellow/swm" in out and "no world model (--model-ogbench)" in out
    assert "eval/MS1/idql" not in out  # multi-step rows have base and SWM only
    assert load_script().main(["--root", str(root), "--model-langtable", str(lt_model), "--dry-run",
                               "--rows", "push", "--columns", "base,swm"]) == 0
    out = capsys.readouterr().out
    assert "idql" not in out and "avd" not in out and "noisy" not in out and "ogbench" not in out
    assert out.count("eval/") == 10
    assert load_script().main(["--root", str(root), "--rows", "nope", "--dry-run"]) == 2
    assert "unknown nope" in capsys.readouterr().err
    assert load_script().main(["--root", str(root), "--train-set", "bogus=1", "--dry-run"]) == 2
    assert "KIND.KEY=VALUE" in capsys.readouterr().err
    assert load_script().main(["--root", str(root), "--poll", "0", "--dry-run"]) == 2
    assert "--poll must be > 0" in capsys.readouterr().err


def test_cells_run_elsewhere_join_the_table_by_fingerprint_without_replaying(lt_model, avd_run, tmp_path, monkeypatch,
                                                                            capsys):
    """--policy-run uses a trained base; --adopt copies a plain evaluation's episodes into the cell
    (another path to the same weights is fine) and nothing is replayed; other settings or other
    weights are refused in one line, and the user's typos too."""
    from swmctl.evaluation import runner

    first = tiny_config(tmp_path / "a", lt_model, avd_run, columns=("base",), seeds=(6000, 6001))
    done = im.run_table(first, say=lambda s: None)["rows"][0]["cells"]["base"]
    run = tmp_path / "a" / "policies" / PUSH
    link = tmp_path / "link_to_run"
    link.symlink_to(run)
    source = tmp_path / "plain_eval"  # what `swmctl eval --policy RUN --seeds 6000-6001` writes
    evaluate(EvalConfig(world="langtable", task=PUSH, seeds=(6000, 6001), policy=str(link), planner=None, max_steps=4),
             source)

    def replayed(*a, **k):
        raise AssertionError("an adopted episode was run again")

    monkeypatch.setattr(runner, "_worker_run", replayed)
    cfg = tiny_config(tmp_path / "b", lt_model, avd_run, columns=("base",), seeds=(6000, 6001), stages=("eval",),
                      policy_runs={PUSH: str(run)}, adopt={f"{PUSH}/base": (str(source),)})
    plan = im.Plan(cfg)
    assert set(plan.cells) == {f"eval/{PUSH}/base"}  # no collection, no training
    assert "adopts 2 of 2 episodes from 1 folder(s)" in "\n".join(im.describe(plan))
    table = im.run_table(cfg, say=lambda s: None)
    cell = table["rows"][0]["cells"]["base"]
    assert cell["status"] == "done" and cell["adopted_episodes"] == 2
    assert cell["successes"] == done["successes"] and cell["episodes"] == 2
    assert table["rows"][0]["base_policies"] == [{"task": PUSH, "ood": False, "status": "given", "run": str(run)}]
    wall = sum(json.loads(p.read_text())["wall_s"] for p in (source / "episodes").glob("seed_*.json"))
    assert table["work_s"] >= wall - 0.01  # the adopted episodes' own seconds
    assert "| given |" in (tmp_path / "b" / "table.md").read_text()
    # other settings (longer episodes) or other weights: the cell fails in one line, nothing is copied
    other = tiny_policy(seed=1)
    other.save(tmp_path / "other")
    for name, kw, why in (("c", {"eval_max_steps": 5}, "other settings"),
                          ("d", {"policy_runs": {PUSH: str(tmp_path / "other")}}, "fingerprints do not match")):
        bad = im.run_table(tiny_config(tmp_path / name, lt_model, avd_run, columns=("base",), seeds=(6000, 6001),
                                       stages=("eval",), adopt={f"{PUSH}/base": (str(source),)},
                                       **{"policy_runs": {PUSH: str(run)}, **kw}), say=lambda s: None)
        status = bad["rows"][0]["cells"]["base"]
        assert status["status"] == "failed" and why in status["note"], status
        assert not list((tmp_path / name).glob("eval/*/*/episodes/*.json"))
    mod = load_script()
    for flags, err in ((["--policy-run", PUSH], "use NAME=VALUE"),
                       (["--policy-run", f"push_nope={run}"], "not a task of the table"),
                       (["--policy-run", f"{PUSH}={tmp_path / 'none'}"], "no such run folder"),
                       (["--idql-run", f"{PUSH}={run}", "--idql-run", f"{PUSH}={run}"], "given twice"),
                       (["--rows", PUSH, "--adopt", f"MS1/swm={source}"], "not an evaluation cell"),
                       (["--rows", PUSH, "--adopt", f"{PUSH}/base={tmp_path / 'none'}"], "no such evaluation folder")):
        assert mod.main(["--root", str(tmp_path / "e"), "--model-langtable", str(lt_model), "--dry-run", *flags]) == 2
        out = capsys.readouterr().err.strip()
        assert len(out.splitlines()) == 1 and err in out, (flags, out)


def test_two_parts_of_one_avd_cell_are_adopted_whole_without_replaying(lt_model, avd_run, tmp_path, monkeypatch, capsys):
    """--part runs one evaluation cell's agent on a share of the seeds into its own folder (the AVD
    strips beside it); adopting both parts fills the cell with nothing run again. A cell whose
    policy is not trained, or no such cell, is one line."""
    from swmctl.evaluation import runner

    mod = load_script()
    root, seeds = tmp_path / "t", (6000, 6001)
    with pytest.raises(SwmctlError, match="is not done"):  # nothing collected or trained yet
        im.run_part(tiny_config(root, lt_model, avd_run, columns=("avd",), seeds=(6000,)), f"{PUSH}/avd", tmp_path / "p0")
    im.run_table(tiny_config(root, lt_model, avd_run, columns=("avd",), seeds=seeds, stages=("collect", "train")),
                 say=lambda s: None)
    parts = [tmp_path / "pA", tmp_path / "pB"]
    for seed, folder in zip(seeds, parts):
        info = im.run_part(tiny_config(root, lt_model, avd_run, columns=("avd",), seeds=(seed,)), f"{PUSH}/avd", folder)
        assert info["aggregated"]["episodes"] == 1
        assert [p.name for p in (folder / "episodes").glob("seed_*.json")] == [f"seed_{seed}.json"]
        assert list((folder / "avd_strips").iterdir())  # the part's strips, not the cell's folder

    def replayed(*a, **k):
        raise AssertionError("a part's episode was run again")

    monkeypatch.setattr(runner, "_worker_run", replayed)
    table = im.run_table(tiny_config(root, lt_model, avd_run, columns=("avd",), seeds=seeds, stages=("eval",),
                                     adopt={f"{PUSH}/avd": tuple(map(str, parts))}), say=lambda s: None)
    cell = table["rows"][0]["cells"]["avd"]
    assert cell["status"] == "done" and cell["adopted_episodes"] == 2 and cell["episodes"] == 2, cell
    for flags, err in ((["--part", f"{PUSH}/base={tmp_path / 'x'}"], "not an evaluation cell"),
                       (["--part", f"{PUSH}/avd"], "use NAME=VALUE")):
        assert mod.main(["--root", str(root), "--model-langtable", str(lt_model), "--rows", PUSH,
                         "--columns", "avd", *flags]) == 2
        out = capsys.readouterr().err.strip()
        assert len(out.splitlines()) == 1 and err in out, (flags, out)


def test_table_pairs_each_column_with_its_base_seed_by_seed(lt_model, avd_run, tmp_path):
    """A column's cell counts the seeds it alone won and the base alone won (exact McNemar), on the
    table's seeds only; the group's average pools them."""
    (tmp_path / "run").mkdir()
    cfg = tiny_config(tmp_path / "t", lt_model, avd_run, columns=("base", "swm"), seeds=tuple(range(6000, 6010)),
                      stages=("eval",), policy_runs={PUSH: str(tmp_path / "run")})
    plan = im.Plan(cfg)
    markers = im.Markers(plan.root)
    wins = {"base": {6000, 6001, 6002}, "swm": set(range(6001, 6009)) | {6010}}  # 6010: not a table seed
    for column, won in wins.items():
        cell = plan.cells[f"eval/{PUSH}/{column}"]
        for seed in [*range(6000, 6010), 6010]:
            rec = {"seed": seed, "success": seed in won, "steps": 4, "plans": 1, "plan_s": 0.1, "wall_s": 1.0}
            (cell.out / "episodes").mkdir(parents=True, exist_ok=True)
            (cell.out / "episodes" / f"seed_{seed}.json").write_text(json.dumps(rec))
        k = len(won & set(cfg.seeds))
        markers.finish(cell, {"episodes": 10, "successes": k, "pc_success": 10.0 * k, "ci95": [0, 100]}, 1.0)
    table = im.table_json(plan, markers)
    swm = table["rows"][0]["cells"]["swm"]
    assert swm["vs_base"] == {"only": 6, "only_base": 1, "p_value": pytest.approx(0.125)}
    assert table["averages"]["push"]["swm"]["vs_base"] == swm["vs_base"]
    assert "vs_base" not in table["rows"][0]["cells"]["base"]
    md = im.table_markdown(table)
    assert "8/10; 6 / 1 (p 0.12) |" in md and "SWM 80.0% [" in md and "(6 / 1, p 0.12)" in md


# (b) --------------------------------------------------------------------------------------------------
class RecordingValue:
    """A value that records the candidates of every call."""

    def __init__(self, value):
        self.value, self.seen = value, []

    def __getattr__(self, name):
        return getattr(self.value, name)

    def __call__(self, actions):
        self.seen.append(actions.detach().clone())
        return self.value(actions)


@pytest.mark.parametrize("n", [3, 16, 20])
def test_mppi_keeps_the_base_proposals_among_its_first_candidates(n):
    rng = np.random.default_rng(0)
    props = rng.uniform(-0.03, 0.03, (n, 16, 2)).astype(np.float32)
    v = RecordingValue(value_fn())
    get_planner("mppi", iterations=2, samples=16, elites=4).plan(v, props, torch.Generator().manual_seed(0))
    first = v.seen[1]  # seen[0] is the proposal's own value before planning
    assert len(first) == max(16, n)  # every proposal is scored, more than `samples` included
    np.testing.assert_allclose(first[:n].numpy(), props, atol=1e-7)
    assert len(v.seen[2]) == 16  # later iterations sample `samples` candidates around the mean


# (c) --------------------------------------------------------------------------------------------------
DONE_Q = "Is the first job done?"


class ConstantProposer:
    def __init__(self, value):
        self.value, self.proposed = value, 0

    def reset(self):
        self.proposed = 0

    def observe(self, frame, info):
        pass

    def propose(self, n, generator):
        self.proposed += 1
        return np.full((n, 16, 2), self.value, np.float32)


def test_agent_switches_the_proposer_with_the_subgoal():
    model = StubModel()
    first = Subgoal("first", (Term(DONE_Q, True, 1.0, done=True),))
    left, right = ConstantProposer(-0.01), ConstantProposer(0.01)
    agent = PlanningAgent(model, TaskSpec("two", "langtable", (first, GO_RIGHT)), None,
                          proposer=SubgoalProposers([left, right]))
    assert np.allclose(agent.act(IMAGE), -0.01) and agent.subgoal_index == 0
    model.done_now = True  # the zero-horizon answer flips: subgoal 1 is done, its proposer hands over
    assert np.allclose(agent.act(IMAGE), 0.01) and agent.subgoal_index == 1
    assert (left.proposed, right.proposed) == (1, 1) and agent.stats.subgoal_switches == [4]
    agent.reset()
    assert agent.proposer.index == 0 and agent.subgoal_index == 0


class FlippingWorldModel:
    """A stub world model: its zero-horizon answers turn to yes after ``flip_after`` frames;
    its answers after actions rise with the first action dimension (differentiable)."""

    def __init__(self, flip_after: int):
        self.action_stats = ActionStats.from_bounds(-0.03, 0.03, dim=2)
        self.network = torch.nn.Linear(1, 1)
        self.flip_after, self.frames = flip_after, 0

    def freeze(self):  # SemanticWorldModel's: eval mode, weights frozen
        self.network.eval().requires_grad_(False)
        return self

    def encode_image(self, image):
        self.frames += 1
        return torch.zeros(1, 4)

    def score(self, image, candidates, questions, prefix_lengths=None, image_features=None):
        a = torch.as_tensor(candidates, dtype=torch.float32)
        prefixes = list(prefix_lengths or [a.shape[1]])
        if a.shape[1] == 0:  # zero horizon: about the current frame
            p = 0.99 if self.frames > self.flip_after else 0.01
            return torch.full((len(a), len(prefixes), len(questions)), p)
        p = torch.sigmoid(a[..., 0].mean(1) / 0.03)
        return p[:, None, None].expand(len(a), len(prefixes), len(questions))


@pytest.mark.parametrize("planner, settings, proposals", [(None, {}, 1), ("gradient", {"iterations": 1}, 1),
                                                        ("select", {}, 2)])
def test_multistep_closed_loop_switches_subgoal_and_policy_on_zero_horizon_answers(planner, settings, proposals,
                                                                                     tmp_path, monkeypatch):
    from swmctl.policies.proposer import PolicyProposer

    stub = FlippingWorldModel(flip_after=2)
    monkeypatch.setattr(SemanticWorldModel, "load", staticmethod(lambda path: stub))
    calls = []
    propose = PolicyProposer.propose
    monkeypatch.setattr(PolicyProposer, "propose", lambda self, n, g: calls.append(id(self)) or propose(self, n, g))
    for i in (0, 1):
        tiny_policy(seed=i).save(tmp_path / f"policy{i}")
    cfg = EvalConfig(world="langtable", task=MS1, seeds=(6000,), model="stub", planner=planner,
                     planner_settings=settings, subgoal_policies=(str(tmp_path / "policy0"), str(tmp_path / "policy1")),
                     max_steps=16, proposals=proposals)
    info = evaluate(cfg, tmp_path / "ev")
    rec = info["per_episode"][0]
    assert rec["steps"] == 16 and rec["subgoal_reached"] == 1
    assert rec["subgoal_switch_steps"] == [8]  # judged done before the third chunk (after 2 frames)
    # the stub judged wrongly: the env's own progress says the first push was not done then
    assert rec["true_subgoal_at_switch"] == [0] and rec["true_subgoals_done"] == 0
    assert rec["true_subgoal_done_steps"] == []
    assert rec["true_subgoal_at_decision"] == [0, 0, 0, 0]  # one per chunk of 4 steps
    agg = info["aggregated"]
    assert (agg["first_subgoal_done"], agg["subgoal_switches"], agg["premature_switches"]) == (0, 1, 1)
    assert agg["missed_switches"] == 0 and agg["median_switch_delay_steps"] is None
    assert len(calls) == 4 and calls[0] == calls[1] != calls[2] == calls[3]  # the second policy took over
    saved = json.loads((tmp_path / "ev" / "eval_config.json").read_text())
    assert saved["subgoal_policies"] == [str(tmp_path / "policy0"), str(tmp_path / "policy1")]


def test_subgoal_trace_shows_each_decisions_done_scores_the_agents_subgoal_and_the_envs(tmp_path, monkeypatch):
    trace = load_repo_script("benchmarks/subgoal_trace.py")
    monkeypatch.setattr(SemanticWorldModel, "load", staticmethod(lambda path: FlippingWorldModel(flip_after=2)))
    for i in (0, 1):
        tiny_policy(seed=i).save(tmp_path / f"policy{i}")
    cfg = EvalConfig(world="langtable", task=MS1, seeds=(6000,), model="stub", planner=None, max_steps=16,
                     subgoal_policies=(str(tmp_path / "policy0"), str(tmp_path / "policy1")))
    out = trace.trace_episode(cfg, 6000)
    rows = out["decisions"]
    assert out["steps"] == 16 and [r["step"] for r in rows] == [0, 4, 8, 12]
    assert [r["subgoal"] for r in rows] == [0, 0, 1, 1] and rows[2]["subgoal_before"] == 0
    assert rows[0]["done_scores"][0] < 0.5 < rows[2]["done_scores"][0]  # the stub's answers flipped to yes
    assert all(r["env_subgoal"] == 0 for r in rows)  # the env never saw the first push done: premature
    assert out["env_changes"] == [] and out["between_decisions"] == 0
    # grasped at step 5 for 2 steps (no decision at 4..6), again from 11 to 14 (decision 12 inside it)
    assert trace.between_decisions(rows, [(5, 1), (7, 0), (11, 1), (15, 0)], 16, 2) == 1
    assert trace.between_decisions(rows, [(13, 1)], 16, 2) == 1  # to the end, no decision after 12
    assert trace.between_decisions(rows, [(12, 1)], 16, 2) == 0
    assert trace.between_decisions(rows, [(12, 1), (14, 2)], 14, 2) == 0  # success ends it: no test to miss


def test_subgoal_trace_sums_up_spells_by_length_and_what_the_completion_test_read_in_them():
    trace = load_repo_script("benchmarks/subgoal_trace.py")

    def dec(step, score, on=0, env=0):  # noqa: ANN001
        return {"step": step, "done_scores": [score, 0.0], "subgoal_before": on, "subgoal": on, "env_subgoal": env}

    # a touch between decisions (5), a lift read at 12 and 16 that passes, then placed (success at 21)
    lifted = {"steps": 21, "env_changes": [(5, 1), (6, 0), (11, 1), (21, 2)],
              "decisions": [dec(0, 0.0), dec(4, 0.1), dec(8, 0.2), dec(12, 0.6, env=1), dec(16, 0.95, env=1),
                            dec(20, 0.1, on=1, env=1)]}
    # a 2-step slip read once at 0.7, and a stack straight from no grasp at the last step (not a spell)
    slipped = {"steps": 9, "env_changes": [(4, 1), (6, 0), (9, 2)],
               "decisions": [dec(0, 0.0), dec(4, 0.7, env=1), dec(8, 0.3)]}
    assert trace.spells(lifted, 0, 2) == [(5, 6), (11, 22)] and trace.spells(slipped, 0, 2) == [(4, 6)]
    s = trace.summarise([lifted, slipped], 0, 0.9, 2)
    b = s["spells_by_length"]
    assert b["1-1"] == {"spells": 1, "no_decision": 1, "passed": 0, "above_0.5": 0, "at_most_0.5": 0,
                        "agent_elsewhere": 0}
    assert (b["2-3"]["spells"], b["2-3"]["above_0.5"]) == (1, 1) and (b["10+"]["spells"], b["10+"]["passed"]) == (1, 1)
    assert (s["frames"], s["done_frames"]) == (8, 3)  # the decision on subgoal 1 is not a read of subgoal 0
    # done frames 0.6, 0.95, 0.7 against not done 0, 0.1, 0.2, 0, 0.3: every pair in order
    assert s["auc"] == pytest.approx(1.0)
    assert s["frame_rates"]["0.9"] == {"done_passing": pytest.approx(1 / 3), "not_done_passing": 0.0}
    assert s["frame_rates"]["0.5"]["done_passing"] == pytest.approx(1.0)


def test_subgoal_summary_counts_premature_missed_and_the_delay_of_switches_on_time():
    from swmctl.evaluation.runner import subgoal_summary

    def rec(success, done_at, switched_at, true_at):
        return {"success": success, "true_subgoals_done": len(done_at), "true_subgoal_done_steps": done_at,
                "subgoal_switch_steps": switched_at, "true_subgoal_at_switch": true_at}

    records = [rec(True, [30, 70], [36], [1]),   # on time, 6 steps late; the last subgoal needs no switch
               rec(False, [20], [32], [1]),      # on time, 12 steps late, second push failed
               rec(False, [40], [], []),         # the env saw the first push done; the agent never left it
               rec(False, [], [12], [0]),        # premature: nothing was done
               rec(True, [50, 90], [], [])]      # both done without a switch: the first one was missed
    agg = subgoal_summary(records)
    assert (agg["first_subgoal_done"], agg["subgoal_switches"], agg["premature_switches"]) == (4, 3, 1)
    assert agg["missed_switches"] == 2 and agg["median_switch_delay_steps"] == 9.0
    old = [{k: v for k, v in r.items() if k != "true_subgoal_done_steps"} for r in records]
    assert "missed_switches" not in subgoal_summary(old)  # records from before the field still summarise
    assert "missed_at_a_decision" not in agg  # no record says what the env held at the decisions


def test_missed_switches_tell_a_subgoal_done_at_a_decision_from_one_done_only_between_two():
    from swmctl.evaluation.runner import subgoal_summary

    def rec(done_at, at_decision):  # grasped at done_at, never left the first subgoal
        return {"success": False, "true_subgoals_done": len(done_at), "true_subgoal_done_steps": done_at,
                "subgoal_switch_steps": [], "true_subgoal_at_switch": [], "true_subgoal_at_decision": at_decision}

    held = rec([9], [0, 0, 1, 1, 0])      # still grasped at two decisions: the completion test said no
    flicker = rec([13], [0, 0, 0, 0, 0])  # grasped for a step between two decisions: never before the test
    agg = subgoal_summary([held, flicker, rec([], [0, 0])])
    assert agg["missed_switches"] == 2 and agg["missed_at_a_decision"] == 1
    assert "missed_at_a_decision" not in subgoal_summary([held, {k: v for k, v in flicker.items()
                                                                 if k != "true_subgoal_at_decision"}])


def test_subgoal_summary_follows_the_subgoal_each_switch_left_when_the_agent_goes_back():
    from swmctl.evaluation.runner import subgoal_summary

    # switched at 12 (premature), judged the first push undone at 20, switched again at 36 (on time)
    went_back = {"success": False, "true_subgoals_done": 1, "true_subgoal_done_steps": [30],
                 "subgoal_switch_steps": [12, 36], "true_subgoal_at_switch": [0, 1],
                 "subgoal_switched_from": [0, 0], "subgoal_revert_steps": [20]}
    agg = subgoal_summary([went_back])
    assert (agg["subgoal_switches"], agg["premature_switches"], agg["subgoal_reverts"]) == (2, 1, 1)
    assert agg["missed_switches"] == 0 and agg["median_switch_delay_steps"] == 6.0
    assert "subgoal_reverts" not in subgoal_summary([{**went_back, "subgoal_revert_steps": []}])


def test_undo_threshold_is_checked_and_kept_out_of_old_identities(tmp_path):
    base = dict(world="ogbench", task="stack_blue_yellow", seeds=(6000,), model="m", planner="mppi")
    assert "undo_threshold" not in EvalConfig(**base).identity()  # old evaluations still resume
    assert EvalConfig(**base, undo_threshold=0.1).identity()["undo_threshold"] == 0.1
    assert EvalConfig(**base, undo_threshold=0.1).task_spec().subgoals[0].undo_threshold == 0.1
    for bad, message in ((0.95, "below the completion threshold"), (1.5, "in \\(0, 1\\)")):
        with pytest.raises(SwmctlError, match=message):
            EvalConfig(**base, undo_threshold=bad).check()
    with pytest.raises(SwmctlError, match="below the completion threshold 0.5"):
        EvalConfig(**base, done_threshold=0.5, undo_threshold=0.6).check()


def test_subgoal_policies_are_checked():
    from swmctl.errors import SwmctlError

    base = dict(world="langtable", task=MS1, seeds=(6000,), planner=None)
    with pytest.raises(SwmctlError, match="needs a world model"):
        EvalConfig(**base, subgoal_policies=("a", "b")).check()
    with pytest.raises(SwmctlError, match="2 subgoal"):
        EvalConfig(**base, model="m", subgoal_policies=("a",)).check()
    assert "subgoal_policies" not in EvalConfig(**base, policy="p").identity()  # old evaluations still resume
