"""swmctl train / train --eval-only / ask from the command line, on a tiny real LangTable run."""

import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from swmctl.data.store import TrajectoryStore


def swmctl(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "swmctl", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    r = swmctl("collect", "--policy", "play", "--seeds", "0-2", "--max-steps", "12", "--out", root / "play")
    assert r.returncode == 0, r.stderr
    r = swmctl("make-saqa", root / "play", "--out", root / "saqa", "--horizons", "3", "--max-horizon", "8",
               "--test-seeds", "2", "--no-progress")
    assert r.returncode == 0, r.stderr
    (root / "cfg.yaml").write_text("eval_every: 10\neval_rows: 128\nimages_per_batch: 4\n"
                                   "model: {d_model: 32, conv_channels: 32, head_hidden: 64}\n")
    r = swmctl("train", "--saqa", root / "saqa", "--out", root / "run", "--config", root / "cfg.yaml", "--max-steps", "20",
               "--seed", "1")
    assert r.returncode == 0, r.stderr
    assert "trained to step 20" in r.stdout
    ep = TrajectoryStore(root / "play").load(0)
    Image.fromarray(ep.rgb[0]).save(root / "frame.png")
    np.save(root / "actions.npy", ep.actions[:6])
    return root


def test_ask_on_a_real_saved_frame(run):
    r = swmctl("ask", run / "frame.png", "Is the red moon touching the blue cube?", "Did the red moon move?",
               "--actions", run / "actions.npy", "--model", run / "run", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["actions"] == 6 and len(out["answers"]) == 2
    for a in out["answers"]:
        assert 0.0 <= a["p_yes"] <= 1.0 and a["answer"] == ("yes" if a["p_yes"] >= 0.5 else "no")
    plain = swmctl("ask", run / "frame.png", "Is the red moon touching the blue cube?", "--model", run / "run")
    assert plain.returncode == 0 and "p(yes)=" in plain.stdout


def test_eval_only_reports_per_family(run):
    r = swmctl("train", "--eval-only", "--model", run / "run", "--saqa", run / "saqa", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)["test"]
    assert 0 <= rep["accuracy"] <= 1 and rep["per_family"] and "ece" in rep and rep["per_bucket"]


@pytest.mark.parametrize("make, msg", [
    (lambda d: ("ask", d / "frame.png", "Is it?", "--model", d / "nope"), "no such model"),
    (lambda d: ("ask", d / "missing.png", "Is it?", "--model", d / "run"), "no such image"),
    (lambda d: ("ask", d / "small.png", "Is it?", "--model", d / "run"), "expects 180x320"),
    (lambda d: ("ask", d / "frame.png", "Is it?", "--actions", d / "bad_shape.npy", "--model", d / "run"), "shape"),
    (lambda d: ("ask", d / "frame.png", "Is it?", "--actions", d / "nan.npy", "--model", d / "run"), "NaN"),
    (lambda d: ("train", "--saqa", d / "saqa", "--out", d / "x", "--base-model", d), "config.json missing"),
    (lambda d: ("train", "--saqa", d / "nope", "--out", d / "x"), "no such SAQA"),
    (lambda d: ("train", "--saqa", d / "saqa", "--out", d / "x", "--max-minutes", "0"), "--max-minutes must be > 0"),
    (lambda d: ("train", "--kind", "policy", "--data", d, "--out", d / "x"), "needs --task"),
    (lambda d: ("train", "--kind", "dance"), "--kind must be"),
])
def test_bad_input_is_one_line_exit_2(run, make, msg):
    Image.fromarray(np.zeros((10, 10, 3), np.uint8)).save(run / "small.png")
    np.save(run / "bad_shape.npy", np.zeros((4, 3), np.float32))
    np.save(run / "nan.npy", np.full((4, 2), np.nan, np.float32))
    r = swmctl(*make(run))
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and msg in lines[0], r.stderr


def test_two_cpu_processes_through_accelerate(run, tmp_path):
    """The multi-process path: 2 CPU processes (torchrun sets the ranks; accelerate wraps the model in
    DDP over gloo) train, average gradients and checkpoint once."""
    import os

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "-m", "swmctl", "train",
           "--saqa", str(run / "saqa"), "--out", str(tmp_path / "ddp"), "--config", str(run / "cfg.yaml"),
           "--max-steps", "10"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    lines = [json.loads(x) for x in (tmp_path / "ddp" / "log.jsonl").read_text().splitlines()]
    assert [x["step"] for x in lines] == [10]  # written once, by the main process
    assert lines[0]["processes"] == 2
    assert (tmp_path / "ddp" / "best" / "model.safetensors").is_file()
