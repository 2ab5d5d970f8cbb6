"""Bad inputs by class (issue 14): each gives exit code 2, one line on stderr, no traceback, and
leaves every existing file as it was. Plus folder locks, time checkpoints and resume messages.

The commands run in this process through ``swmctl.cli.main`` (fast: torch is imported once); the
concurrency and kill tests run real subprocesses.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from swmctl.errors import SwmctlError

REPO = Path(__file__).resolve().parents[1]
Q = "Did the red moon move?"
TINY = "eval_every: 10\neval_rows: 64\nimages_per_batch: 4\nmodel: {d_model: 32, conv_channels: 32, head_hidden: 64}\n"


def run_cli(*args, cwd: Path | None = None, capfd=None) -> tuple[int, str, str]:
    """``swmctl ARGS`` in this process: (exit code, stdout, stderr). An exception that escapes
    ``main()`` (a traceback for the user) fails the test."""
    from swmctl.cli import main

    old_argv, old_cwd = sys.argv, os.getcwd()
    sys.argv = ["swmctl", *map(str, args)]
    if cwd is not None:
        os.chdir(cwd)
    code = 0
    try:
        main()
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        sys.argv = old_argv
        os.chdir(old_cwd)
    out, err = capfd.readouterr() if capfd is not None else ("", "")
    return code, out, err


def _sigint_as_in_a_terminal() -> None:
    # A suite started in the background (`nohup pytest &`) ignores SIGINT, as the shell sets for
    # background jobs, and a child inherits that: its Python then never raises KeyboardInterrupt.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def swmctl_proc(*args, **kw) -> subprocess.Popen:
    """``python -m swmctl ARGS`` as a user's terminal would start it (Ctrl-C reaches it)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-m", "swmctl", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=REPO,
                            preexec_fn=_sigint_as_in_a_terminal, **kw)


def snapshot(root: Path) -> dict[str, str]:
    return {str(p): hashlib.sha1(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def fx(tmp_path_factory):
    """A 3-episode play collection, a SAQA set (test seed 2), one without a test split, a tiny
    world model trained 20 steps, a frame and its actions, and a one-episode evaluation."""
    root = tmp_path_factory.mktemp("bad")
    steps = [
        ("collect", "--policy", "play", "--seeds", "0-2", "--max-steps", "12", "--out", root / "play"),
        ("make-saqa", root / "play", "--out", root / "saqa", "--horizons", "3", "--max-horizon", "8",
         "--test-seeds", "2", "--no-progress"),
        ("make-saqa", root / "play", "--out", root / "saqa_notest", "--horizons", "2", "--test-fraction", "0",
         "--no-progress"),
        ("train", "--saqa", root / "saqa", "--out", root / "run", "--config", root / "cfg.yaml", "--max-steps", "20"),
        ("eval", "--task", "reach_blue_cube", "--model", root / "run", "--seeds", "6000", "--max-steps", "4",
         "--horizon", "4", "--subchunk", "2", "--execute", "4", "--videos", "0", "--set", "iterations=1",
         "--set", "samples=4", "--set", "elites=2", "--out", root / "eval", "--no-progress"),
    ]
    (root / "cfg.yaml").write_text(TINY)
    for argv in steps:
        code, _, _ = run_cli(*argv)
        assert code == 0, argv
    from swmctl.data.store import TrajectoryStore

    ep = TrajectoryStore(root / "play").load(0)
    Image.fromarray(ep.rgb[0]).save(root / "frame.png")
    np.save(root / "actions.npy", ep.actions[:6])
    return root


def expect_one_line_error(fx: Path, capfd, *args, match: str, cwd: Path | None = None, also: Path | None = None) -> str:
    roots = [fx] + ([also] if also is not None else [])
    before = [snapshot(r) for r in roots]
    code, out, err = run_cli(*args, cwd=cwd, capfd=capfd)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, (code, out, err)
    assert "Traceback" not in err
    assert len(lines) == 1 and match in lines[0], err
    assert [snapshot(r) for r in roots] == before, "existing files changed"
    return lines[0]


def corrupt_copy(fx: Path, name: str, dst: Path) -> Path:
    shutil.copytree(fx / name, dst / name)
    return dst / name


# --- checkpoint folders ----------------------------------------------------------------------------

@pytest.mark.parametrize("fault, match", [
    (lambda c: (c / "config.json").write_text(""), "config.json"),
    (lambda c: (c / "config.json").write_text(json.dumps({**json.loads((c / "config.json").read_text()),
                                                          "d_model": "big"})), "d_model must be an integer"),
    (lambda c: open(c / "model.safetensors", "r+b").truncate(5000), "model.safetensors is truncated"),
    (lambda c: (c / "model.safetensors").write_bytes(b""), "empty or truncated"),
    (lambda c: (c / "tokenizer.json").write_text('{"x": 1}'), "tokenizer.json"),
    (lambda c: (c / "swm.json").write_text('{"world": "mars", "source_image_size": [180, 320]}'), "'world'"),
    (lambda c: (c / "model.safetensors").unlink(), "model.safetensors missing"),
])
def test_corrupt_checkpoint(fx, tmp_path, capfd, fault, match):
    run = corrupt_copy(fx, "run", tmp_path)
    fault(run / "best")
    expect_one_line_error(fx, capfd, "ask", fx / "frame.png", Q, "--model", run, match=match, also=tmp_path)
    expect_one_line_error(fx, capfd, "plan", "--model", run, "--task", "reach_blue_cube", "--image", fx / "frame.png",
                          "--out", tmp_path / "p.npy", match=match, also=tmp_path)


# --- collection manifests --------------------------------------------------------------------------

@pytest.mark.parametrize("edit, match", [
    (lambda m: [], "a JSON object expected"),
    (lambda m: {k: v for k, v in m.items() if k != "episodes"}, "field 'episodes' is missing"),
    (lambda m: {**m, "episodes": {k: {**v, "num_steps": "x"} for k, v in m["episodes"].items()}},
     "'num_steps' must be an integer"),
    (lambda m: {**m, "shards": 3}, "'shards' must be a list"),
])
def test_corrupt_manifest(fx, tmp_path, capfd, edit, match):
    c = corrupt_copy(fx, "play", tmp_path)
    (c / "manifest.json").write_text(json.dumps(edit(json.loads((c / "manifest.json").read_text()))))
    expect_one_line_error(fx, capfd, "make-saqa", c, "--out", tmp_path / "s", "--no-progress", match=match, also=tmp_path)
    expect_one_line_error(fx, capfd, "collect", "--policy", "play", "--seeds", "0-2", "--max-steps", "12", "--out", c,
                          match=match, also=tmp_path)
    assert not (tmp_path / "s").exists()


# --- SAQA meta.json --------------------------------------------------------------------------------

@pytest.mark.parametrize("text, match", [
    ("[]", "a JSON object expected"), ("{}", "field 'format'"), ("", "corrupt SAQA description"),
])
def test_corrupt_saqa_meta(fx, tmp_path, capfd, text, match):
    s = corrupt_copy(fx, "saqa", tmp_path)
    (s / "meta.json").write_text(text)
    expect_one_line_error(fx, capfd, "train", "--saqa", s, "--out", tmp_path / "r", "--max-steps", "2", match=match,
                          also=tmp_path)
    expect_one_line_error(fx, capfd, "train", "--eval-only", "--model", fx / "run", "--saqa", s, match=match, also=tmp_path)


# --- trainer run state -----------------------------------------------------------------------------

@pytest.mark.parametrize("fault, match", [
    (lambda p: open(p, "r+b").truncate(100), "cannot read the run state"),
    (lambda p: p.write_text("hello"), "cannot read the run state"),
])
def test_corrupt_run_state(fx, tmp_path, capfd, fault, match):
    run = corrupt_copy(fx, "run", tmp_path)
    fault(run / "trainer_state.pt")
    expect_one_line_error(fx, capfd, "train", "--saqa", fx / "saqa", "--out", run, "--config", fx / "cfg.yaml",
                          "--max-steps", "40", match=match, also=tmp_path)


def test_optimizer_state_of_the_wrong_structure(fx, tmp_path, capfd):
    import torch

    run = corrupt_copy(fx, "run", tmp_path)
    st = torch.load(run / "trainer_state.pt", weights_only=True)
    st["step"] = "ten"
    torch.save(st, run / "trainer_state.pt")
    expect_one_line_error(fx, capfd, "train", "--saqa", fx / "saqa", "--out", run, "--config", fx / "cfg.yaml",
                          "--max-steps", "40", match="field 'step' must be an integer", also=tmp_path)


# --- evaluation episode files ----------------------------------------------------------------------

EVAL = ("eval", "--task", "reach_blue_cube", "--seeds", "6000", "--max-steps", "4", "--horizon", "4", "--subchunk", "2",
        "--execute", "4", "--videos", "0", "--set", "iterations=1", "--set", "samples=4", "--set", "elites=2",
        "--no-progress")


@pytest.mark.parametrize("update, match", [
    ({"plans": "x"}, "field 'plans' must be an integer"), ({"success": "yes"}, "'success' must be true or false"),
    ({"seed": 7}, "not the seed of its file name"),
])
def test_corrupt_eval_episode(fx, tmp_path, capfd, update, match):
    e = corrupt_copy(fx, "eval", tmp_path)
    p = e / "episodes" / "seed_6000.json"
    p.write_text(json.dumps({**json.loads(p.read_text()), **update}))
    expect_one_line_error(fx, capfd, *EVAL, "--model", fx / "run", "--out", e, match=match, also=tmp_path)
    assert p.exists()  # never deleted: the user decides


# --- YAML configs ------------------------------------------------------------------------------------

@pytest.mark.parametrize("text, match", [
    ("lr: fast\n", "lr must be a number"), ("model: 5\n", "model must be a mapping"),
    ("model: {bogus: 1}\n", "unknown model option(s) bogus"), ("bogus: 1\n", "unknown config option(s) bogus"),
    ("eval_every: 2.5\n", "eval_every must be an integer"), ("lr: .nan\n", "finite"),
    ("model: {d_model: 0}\n", "d_model must be >= 1"), ("checkpoint_minutes: 0\n", "checkpoint_minutes must be > 0"),
])
def test_bad_train_config(fx, tmp_path, capfd, text, match):
    (tmp_path / "c.yaml").write_text(text)
    line = expect_one_line_error(fx, capfd, "train", "--saqa", fx / "saqa", "--out", tmp_path / "r", "--config",
                                 tmp_path / "c.yaml", "--max-steps", "2", match=match, also=tmp_path)
    assert "c.yaml" in line  # names the file
    assert not (tmp_path / "r").exists()


def test_bad_policy_config(fx, tmp_path, capfd):
    (tmp_path / "c.yaml").write_text("model: {bogus: 1}\n")
    expect_one_line_error(fx, capfd, "train", "--kind", "policy", "--data", fx / "play", "--task", "reach_blue_cube",
                          "--out", tmp_path / "p", "--config", tmp_path / "c.yaml", match="unknown model option(s) bogus")


# --- actions files -----------------------------------------------------------------------------------

@pytest.mark.parametrize("make, match", [
    (lambda d: np.savez(d / "a.npz", a=np.zeros((4, 2), np.float32)) or d / "a.npz", ".npz archive"),
    (lambda d: np.save(d / "a.npy", np.full((4, 2), 1e30, np.float32)) or d / "a.npy", "action bounds"),
    (lambda d: np.save(d / "a.npy", np.full((4, 2), np.nan, np.float32)) or d / "a.npy", "NaN"),
    (lambda d: ((d / "a.npy").write_text("0.1 0.2\n"), d / "a.npy")[1], "not a .npy array file"),
    (lambda d: np.save(d / "a.npy", np.zeros((2, 4, 2), np.float32)) or d / "a.npy", "shape (T, action_dim)"),
])
def test_bad_actions(fx, tmp_path, capfd, make, match):
    path = make(tmp_path)
    expect_one_line_error(fx, capfd, "ask", fx / "frame.png", Q, "--actions", path, "--model", fx / "run", match=match,
                          also=tmp_path)


# --- numbers -----------------------------------------------------------------------------------------

PLAN = ("plan", "--task", "reach_blue_cube", "--set", "iterations=1", "--set", "samples=4", "--set", "elites=2")


@pytest.mark.parametrize("args, match", [
    (lambda d: ("train", "--saqa", d / "saqa", "--out", "r", "--max-minutes", "nan"), "--max-minutes must be a finite"),
    (lambda d: ("train", "--saqa", d / "saqa", "--out", "r", "--max-minutes", "inf"), "--max-minutes must be a finite"),
    (lambda d: ("train", "--saqa", d / "saqa", "--out", "r", "--seed", "-1"), "--seed must be >= 0"),
    (lambda d: (*PLAN, "--model", d / "run", "--image", d / "frame.png", "--subchunk", "20"), "--subchunk must be <= 16"),
    (lambda d: (*PLAN, "--model", d / "run", "--image", d / "frame.png", "--set", "temperature=.nan"), "finite"),
    (lambda d: (*PLAN, "--model", d / "run", "--image", d / "frame.png", "--set", "iterations=1.5"), "an integer"),
    (lambda d: (*PLAN, "--model", d / "run", "--image", d / "frame.png", "--horizon", "0"), "--horizon must be >= 1"),
    (lambda d: (*EVAL, "--model", d / "run", "--out", "e", "--max-steps", "0"), "--max-steps must be >= 1"),
    (lambda d: (*EVAL, "--model", d / "run", "--out", "e", "--proposals", "0"), "--proposals must be >= 1"),
    (lambda d: (*EVAL, "--model", d / "run", "--out", "e", "--planner", "select"), "--planner select picks the best"),
    (lambda d: (*EVAL, "--model", d / "run", "--out", "e", "--objective", "p"), "unknown objective 'p'"),
    (lambda d: (*EVAL, "--model", d / "run", "--out", "e", "--undo-threshold", "0.95"), "below the completion threshold"),
    (lambda d: (*EVAL, "--model", d / "run", "--out", "e", "--undo-threshold", "nan"), "--undo-threshold must be in (0, 1)"),
    (lambda d: (*PLAN, "--model", d / "run", "--image", d / "frame.png", "--objective", "log"), "unknown objective"),
    (lambda d: ("make-saqa", d / "play", "--out", "s", "--seed", "-1"), "--seed must be >= 0"),
    (lambda d: ("make-saqa", d / "play", "--out", "s", "--test-fraction", "nan"), "finite"),
    (lambda d: ("collect", "--policy", "noisy", "--task", "reach_blue_cube", "--noise-scale", "nan", "--out", "o"),
     "--noise-scale must be a finite"),
])
def test_bad_numbers(fx, tmp_path, capfd, args, match):
    expect_one_line_error(fx, capfd, *args(fx), match=match, cwd=tmp_path, also=tmp_path)
    assert not list(tmp_path.iterdir())  # no output folder or file was made


def test_usage_errors_are_one_line_too(fx, tmp_path, capfd):
    expect_one_line_error(fx, capfd, "collect", "--workers", "0", "--out", tmp_path / "o", match="--workers")
    expect_one_line_error(fx, capfd, "plan", "--horizon", "x", match="--horizon")


# --- images ------------------------------------------------------------------------------------------

def test_grayscale_and_rgba_are_converted_with_a_note(fx, tmp_path, capfd):
    for mode in ("L", "RGBA"):
        Image.open(fx / "frame.png").convert(mode).save(tmp_path / f"{mode}.png")
        code, out, err = run_cli("ask", tmp_path / f"{mode}.png", Q, "--model", fx / "run", "--json", capfd=capfd)
        assert code == 0 and f"note: image {tmp_path / f'{mode}.png'} is {mode}, converted to RGB" in err
        assert 0 <= json.loads(out)["answers"][0]["p_yes"] <= 1


def test_other_image_modes_are_refused(fx, tmp_path, capfd):
    Image.open(fx / "frame.png").convert("CMYK").save(tmp_path / "c.jpg")
    expect_one_line_error(fx, capfd, "ask", tmp_path / "c.jpg", Q, "--model", fx / "run", match="has mode CMYK")


# --- output folders ----------------------------------------------------------------------------------

def test_outputs_never_go_into_another_tools_folder(fx, tmp_path, capfd):
    collect = ("collect", "--policy", "play", "--seeds", "0", "--max-steps", "5")
    expect_one_line_error(fx, capfd, *collect, "--out", fx / "run", match="holds a world-model run")
    expect_one_line_error(fx, capfd, "make-saqa", fx / "play", "--out", fx / "eval", "--no-progress",
                          match="holds an evaluation")
    expect_one_line_error(fx, capfd, "make-saqa", fx / "play", "--out", fx / "run", "--no-progress",
                          match="holds a world-model run")
    expect_one_line_error(fx, capfd, "train", "--saqa", fx / "saqa", "--out", fx / "play", match="holds a collection")
    expect_one_line_error(fx, capfd, *PLAN, "--model", fx / "run", "--image", fx / "frame.png",
                          "--out", fx / "play" / "manifest.json", match="must end in .npy")
    expect_one_line_error(fx, capfd, *PLAN, "--model", fx / "run", "--image", fx / "frame.png",
                          "--out", fx / "play" / "plan.npy", match="inside a collection")
    (tmp_path / "afile").write_text("mine")
    expect_one_line_error(fx, capfd, *collect, "--out", tmp_path / "afile", match="is a file, not a folder", also=tmp_path)
    expect_one_line_error(fx, capfd, *collect, "--out", tmp_path / "afile" / "sub", match="is a file, not a folder",
                          also=tmp_path)
    expect_one_line_error(fx, capfd, *EVAL, "--model", fx / "run", "--out", tmp_path / "afile" / "e",
                          match="is a file, not a folder", also=tmp_path)


@pytest.mark.parametrize("meta, kind", [
    ({"format": "swmctl-idql"}, "IDQL run"), ({"format": "swmctl-avd"}, "AVD run"),
    ({"format": ["swmctl-idql"]}, "world-model run"), ({"format": 3}, "world-model run"),
    (["not", "a", "mapping"], "world-model run"), ("{torn", "world-model run")])
def test_a_run_folders_kind_comes_from_its_checkpoint_format(tmp_path, meta, kind):
    from swmctl.utils.outdirs import folder_kinds

    (tmp_path / "last").mkdir()
    text = meta if isinstance(meta, str) else json.dumps(meta)
    (tmp_path / "last" / "config.json").write_text(text)
    assert folder_kinds(tmp_path) == {kind: "last/"}


def test_shards_without_a_manifest_are_never_deleted(fx, tmp_path, capfd):
    c = corrupt_copy(fx, "play", tmp_path)
    (c / "manifest.json").unlink()
    expect_one_line_error(fx, capfd, "collect", "--policy", "play", "--seeds", "0-2", "--max-steps", "12", "--out", c,
                          match="but no manifest.json", also=tmp_path)
    assert (c / "shard_00000.hdf5").is_file()


# --- data checks -------------------------------------------------------------------------------------

def test_data_that_would_make_a_wrong_dataset(fx, tmp_path, capfd):
    expect_one_line_error(fx, capfd, "make-saqa", fx / "play", "--out", tmp_path / "s", "--test-seeds", "900-910",
                          "--no-progress", match="--test-seeds matches no episode")
    og = corrupt_copy(fx, "play", tmp_path)
    og = og.rename(tmp_path / "og")
    m = json.loads((og / "manifest.json").read_text())
    m["config"]["env"] = m["env"] = "ogbench"
    (og / "manifest.json").write_text(json.dumps(m))
    expect_one_line_error(fx, capfd, "make-saqa", fx / "play", og, "--out", tmp_path / "s", "--no-progress",
                          match="different worlds", also=tmp_path)
    import h5py

    nan = corrupt_copy(fx, "play", tmp_path)
    with h5py.File(nan / "shard_00000.hdf5", "r+") as f:
        d = f["data/demo_0/states/block_xy"]
        a = d[()]
        a[3] = np.nan
        d[...] = a
    expect_one_line_error(fx, capfd, "make-saqa", nan, "--out", tmp_path / "s", "--no-progress", match="NaN",
                          also=tmp_path)
    assert not (tmp_path / "s" / "saqa.parquet").exists()


def test_unknown_template_polarity(fx, tmp_path, capfd, monkeypatch):
    tpl = tmp_path / "tpl"
    shutil.copytree(REPO / "templates" / "questions", tpl)
    lt = tpl / "langtable.yaml"
    lt.write_text(lt.read_text().replace("polarity: negative", "polarity: maybe", 1))
    monkeypatch.setenv("SWMCTL_QUESTION_TEMPLATES", str(tpl))
    expect_one_line_error(fx, capfd, "make-saqa", fx / "play", "--out", tmp_path / "s", "--no-progress",
                          match="polarity must be stated")


def test_options_that_do_not_apply(fx, tmp_path, capfd):
    expect_one_line_error(fx, capfd, "collect", "--policy", "random", "--noise-scale", "0.01", "--out", tmp_path / "o",
                          match="applies to --policy noisy / mix only")
    expect_one_line_error(fx, capfd, *EVAL, "--model", fx / "run", "--planner", "none", "--out", tmp_path / "e",
                          match="--set applies to a planner")


def test_empty_test_split_fails_before_training(fx, tmp_path, capfd):
    expect_one_line_error(fx, capfd, "train", "--saqa", fx / "saqa_notest", "--out", tmp_path / "r", match="no test rows")
    assert not (tmp_path / "r").exists()


def test_eval_only_of_another_worlds_model(fx, tmp_path, capfd):
    run = corrupt_copy(fx, "run", tmp_path)
    p = run / "best" / "swm.json"
    p.write_text(json.dumps({**json.loads(p.read_text()), "world": "ogbench"}))
    expect_one_line_error(fx, capfd, "train", "--eval-only", "--model", run, "--saqa", fx / "saqa",
                          match="is a ogbench model", also=tmp_path)


# --- resume messages, time checkpoints, Ctrl-C, locks ---------------------------------------------------

def test_resume_after_the_budget_says_so(fx, tmp_path, capfd):
    run = corrupt_copy(fx, "run", tmp_path)
    before = snapshot(run)
    code, out, err = run_cli("train", "--saqa", fx / "saqa", "--out", run, "--config", fx / "cfg.yaml",
                             "--max-steps", "20", capfd=capfd)
    out = " ".join(out.split())
    assert code == 0 and "already trained to step 20" in out and "budget" in out and "None" not in out
    assert snapshot(run) == before


def test_time_checkpoint_survives_kill_9_and_resumes(fx, tmp_path):
    """With the first time checkpoint after 1 s and evaluation only every 10**6 steps, a kill -9
    after the checkpoint appeared loses nothing before it: the resumed run continues from its step."""
    import torch

    (tmp_path / "c.yaml").write_text(TINY.replace("eval_every: 10", "eval_every: 1000000")
                                     + "first_checkpoint_minutes: 0.0167\ncheckpoint_minutes: 5\n")
    run = tmp_path / "run"
    p = swmctl_proc("train", "--saqa", fx / "saqa", "--out", run, "--config", tmp_path / "c.yaml", "--max-minutes", "2")
    try:
        deadline = time.time() + 120
        while not (run / "trainer_state.pt").exists() and time.time() < deadline and p.poll() is None:
            time.sleep(0.2)
        assert (run / "trainer_state.pt").exists(), p.communicate()[1][-2000:] if p.poll() is not None else "timeout"
        time.sleep(0.5)
        p.send_signal(signal.SIGKILL)
        p.wait(30)
    finally:
        if p.poll() is None:
            p.kill()
    saved = torch.load(run / "trainer_state.pt", weights_only=True)
    assert saved["step"] > 0 and (run / "last" / "model.safetensors").is_file()
    assert (run / ".swmctl.lock").exists()  # left by the killed process: the next run takes it over
    code, out, err = run_cli("train", "--saqa", fx / "saqa", "--out", run, "--config", tmp_path / "c.yaml",
                             "--max-steps", str(saved["step"] + 3))
    assert code == 0
    log = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    assert log[-1]["step"] == saved["step"] + 3  # resumed from the time checkpoint's step, not from 0
    assert not (run / ".swmctl.lock").exists()


def test_ctrl_c_saves_a_checkpoint(fx, tmp_path):
    (tmp_path / "c.yaml").write_text(TINY.replace("eval_every: 10", "eval_every: 1000000"))
    run = tmp_path / "run"
    p = swmctl_proc("train", "--saqa", fx / "saqa", "--out", run, "--config", tmp_path / "c.yaml", "--max-minutes", "2")
    deadline = time.time() + 120
    while not (run / "config.yaml").exists() and time.time() < deadline and p.poll() is None:
        time.sleep(0.2)
    time.sleep(2)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, err[-2000:]
    assert "interrupted at step" in out and (run / "trainer_state.pt").is_file()
    assert not (run / ".swmctl.lock").exists()


def wait_for_lock(folder: Path, p: subprocess.Popen, timeout: float = 120) -> None:
    deadline = time.time() + timeout
    while not (folder / ".swmctl.lock").exists():
        assert p.poll() is None and time.time() < deadline, p.communicate()[1][-2000:] if p.poll() is not None else "timeout"
        time.sleep(0.1)


def test_two_collects_into_one_folder(tmp_path):
    out = tmp_path / "c"
    first = swmctl_proc("collect", "--policy", "play", "--seeds", "0-3", "--max-steps", "30", "--out", out)
    wait_for_lock(out, first)
    second = swmctl_proc("collect", "--policy", "play", "--seeds", "4-5", "--max-steps", "30", "--out", out)
    _, err2 = second.communicate(timeout=120)
    _, err1 = first.communicate(timeout=300)
    lines = [ln for ln in err2.splitlines() if ln.strip()]
    assert second.returncode == 2 and len(lines) == 1 and f"is in use by pid {first.pid}" in lines[0], err2
    assert first.returncode == 0, err1[-2000:]
    from swmctl.data.store import TrajectoryStore

    assert TrajectoryStore(out).seeds == [0, 1, 2, 3]  # nothing lost, nothing mixed in
    assert not (out / ".swmctl.lock").exists()


def test_ctrl_c_of_a_collect_exits_130_and_keeps_its_episodes(tmp_path):
    out = tmp_path / "c"
    p = swmctl_proc("collect", "--policy", "play", "--seeds", "0-99", "--max-steps", "30", "--out", out)
    deadline = time.time() + 120
    while not list((out / "staging").glob("ep_*.hdf5")):  # an episode finished
        assert p.poll() is None and time.time() < deadline, p.communicate()[1][-2000:] if p.poll() is not None else "timeout"
        time.sleep(0.1)
    p.send_signal(signal.SIGINT)
    out_text, err = p.communicate(timeout=120)
    assert p.returncode == 130, err[-2000:]  # it used to exit 0: typer returns the code, main() dropped it
    said = " ".join(out_text.split())  # rich wraps long lines
    assert re.search(r"interrupted: [1-9]\d* new episodes kept in .* re-run the same command to resume", said), said
    assert not (out / ".swmctl.lock").exists()
    again = swmctl_proc("collect", "--policy", "play", "--seeds", "0-1", "--max-steps", "30", "--out", out)
    out2, err2 = again.communicate(timeout=300)
    assert again.returncode == 0, err2[-2000:]
    kept = re.search(r"\((\d+) already there\)", out2)
    assert kept and int(kept.group(1)) >= 1, out2  # what the interrupted run kept is resumed, not redone


def test_two_trains_into_one_folder(fx, tmp_path):
    (tmp_path / "c.yaml").write_text(TINY)
    run = tmp_path / "run"
    # a budget the second's start-up cannot outlast, even on a loaded machine; stopped below
    first = swmctl_proc("train", "--saqa", fx / "saqa", "--out", run, "--config", tmp_path / "c.yaml",
                        "--max-minutes", "10")
    wait_for_lock(run, first)
    second = swmctl_proc("train", "--saqa", fx / "saqa", "--out", run, "--config", tmp_path / "c.yaml",
                         "--max-minutes", "0.4")
    _, err2 = second.communicate(timeout=120)
    assert first.poll() is None, "the first train ended before the second asked for the folder"
    time.sleep(2)  # the first trains on, undisturbed by the refusal
    first.send_signal(signal.SIGINT)
    out1, err1 = first.communicate(timeout=120)
    assert second.returncode == 2 and f"is in use by pid {first.pid}" in err2 and len(err2.strip().splitlines()) == 1, err2
    assert first.returncode == 130 and "interrupted at step" in out1, err1[-2000:]
    assert (run / "trainer_state.pt").is_file() and not (run / ".swmctl.lock").exists()


def test_stale_lock_of_a_dead_process_is_taken_over(tmp_path, capfd):
    from swmctl.utils.lock import LOCK_NAME, FolderLock, holder_of

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": dead.pid, "command": "swmctl collect ..."}))
    with FolderLock(tmp_path):
        held = json.loads((tmp_path / LOCK_NAME).read_text())
        assert held["pid"] == os.getpid()
        with pytest.raises(SwmctlError, match=f"in use by pid {os.getpid()}"):
            FolderLock(tmp_path).acquire()  # a second holder in the same process is refused too (flock per open)
    assert f"took over the stale lock of pid {dead.pid} (no longer running)" in capfd.readouterr().err
    assert not (tmp_path / LOCK_NAME).exists()
    assert holder_of(tmp_path) is None  # released: nobody holds it


def test_holder_of_names_a_live_holder_and_not_a_stale_file(tmp_path):
    from swmctl.utils.lock import LOCK_NAME, FolderBusy, FolderLock, holder_of

    assert holder_of(tmp_path / "missing") is None
    (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": 1, "command": "swmctl train ..."}))
    assert holder_of(tmp_path) is None  # a file nobody has flocked is no holder
    with FolderLock(tmp_path):
        assert holder_of(tmp_path)["pid"] == os.getpid()
        with pytest.raises(FolderBusy) as e:
            FolderLock(tmp_path).acquire()
        assert e.value.holder["pid"] == os.getpid()
        assert FolderLock(tmp_path / "other").acquire().release() is None  # another folder is free
    assert holder_of(tmp_path) is None


# --- small units -----------------------------------------------------------------------------------

def test_checkpoint_clock():
    from swmctl.model.run_state import CheckpointClock

    c = CheckpointClock(0.0, 30.0, 300.0)
    assert [t for t in (10, 29, 30, 31, 200, 329, 330, 1000) if c.due(t)] == [30, 330, 1000]
    resumed = CheckpointClock(600.0, 30.0, 300.0)
    assert not resumed.due(620) and resumed.due(631)


def test_thread_choice_respects_the_user_and_the_load(monkeypatch):
    from swmctl.utils import threads

    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert threads.choose_threads(note=False) == 3
    assert threads.choose_threads(2, note=False) == 2
    monkeypatch.delenv("OMP_NUM_THREADS")
    monkeypatch.setattr(threads.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(threads, "busy_other_processes", lambda: 1.0)
    assert threads.choose_threads(note=False) == 1
    monkeypatch.setattr(threads, "busy_other_processes", lambda: 0.0)
    assert threads.choose_threads(note=False) == 2
    assert threads.choose_threads(workers=2, note=False) == 1


def test_schema_types():
    from dataclasses import dataclass

    from swmctl.utils.schema import load_dataclass

    @dataclass
    class C:
        n: int = 1
        x: float = 0.5
        t: tuple[int, int] = (1, 2)
        o: str | None = None

    assert load_dataclass(C, {"n": 3, "x": 2, "t": [4, 5]}, "c") == C(3, 2.0, (4, 5))
    for bad, match in (({"n": True}, "n must be an integer"), ({"x": "1"}, "x must be a number"),
                       ({"x": float("inf")}, "finite"), ({"t": [1]}, "list of 2"), ({"o": 3}, "o must be a string"),
                       ({"zz": 1}, "unknown config option")):
        with pytest.raises(SwmctlError, match=match):
            load_dataclass(C, bad, "c")
