"""Fuzz every swmctl subcommand with bad inputs, by class, and count what went wrong.

    OMP_NUM_THREADS=1 python benchmarks/fuzz_cli.py [--work DIR] [--only SUBCOMMAND] [--json OUT]

Builds small real fixtures first (a LangTable play collection of 3 episodes x 12 steps, a SAQA
set, a tiny world model trained for 20 steps, an evaluation folder of one episode), then runs
each bad input as its own process: the heavy modules are imported once and every case is a
``fork`` of that process that runs ``swmctl.cli.main()`` with the case's argv, its stdout and stderr
in files (so a case costs a fraction of a second instead of a fresh interpreter's ~5 s).

Every case is classified:
  traceback  -- "Traceback (most recent call last)" on stderr
  silent     -- exit code 0 (the bad input was accepted) without a note saying what was changed
  noted      -- exit code 0 with a "note:" line, for inputs documented as converted (RGBA images)
  clear      -- exit code 2 and exactly one line on stderr (notes aside), no traceback
  unclear    -- anything else (another exit code, several lines)
and every file that existed before the case (fixtures and the case's own inputs) is hashed
before and after: "changed" counts cases that modified or deleted any of them.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import signal
import sys
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's swmctl, not an installed one

NAN, INF = "nan", "inf"


@dataclass
class Case:
    cmd: str  # the subcommand (for the per-command table)
    klass: str  # the class of bad input
    args: list[str]
    setup: Callable[[Path], None] | None = None  # builds the case's inputs in its folder
    env: dict[str, str] = field(default_factory=dict)
    expect: str = "error"  # "error" | "note" (accepted with a note, e.g. an RGBA image converted)


# --- running one case ---------------------------------------------------------------------------


def run_case(argv: list[str], cwd: Path, env: dict[str, str], timeout: float) -> tuple[int, str, str]:
    out, err = cwd / ".fuzz_stdout", cwd / ".fuzz_stderr"
    pid = os.fork()
    if pid == 0:  # the child: one swmctl command
        try:
            os.chdir(cwd)
            os.environ.update(env)
            fo, fe = os.open(out, os.O_WRONLY | os.O_CREAT | os.O_TRUNC), os.open(err, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.dup2(fo, 1)
            os.dup2(fe, 2)
            sys.argv = ["swmctl", *argv]
            from swmctl.cli import main

            code = 0
            try:
                main()
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
            except BaseException:
                import traceback

                traceback.print_exc()
                code = 1
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(locals().get("code", 1))
    t0 = time.time()
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.time() - t0 > timeout:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            status = -1
            break
        time.sleep(0.02)
    rc = os.waitstatus_to_exitcode(status) if status != -1 else 124
    so, se = out.read_text(errors="replace"), err.read_text(errors="replace")
    out.unlink(missing_ok=True)
    err.unlink(missing_ok=True)
    return rc, so, se


def snapshot(roots: list[Path]) -> dict[str, str]:
    """Path -> sha1 of every file under ``roots`` (the lock file and fuzz outputs aside)."""
    snap = {}
    for root in roots:
        for p in sorted(root.rglob("*")) if root.is_dir() else [root]:
            if p.is_file() and not p.name.startswith(".fuzz_"):
                snap[str(p)] = hashlib.sha1(p.read_bytes()).hexdigest()
    return snap


def classify(rc: int, err: str, expect: str) -> str:
    if "Traceback (most recent call last)" in err:
        return "traceback"
    lines = [ln for ln in err.splitlines() if ln.strip()]
    notes = [ln for ln in lines if ln.startswith("note:")]
    if rc == 0:
        return "noted" if expect == "note" and notes else "silent"
    if rc == 2 and len([ln for ln in lines if not ln.startswith("note:")]) == 1:
        return "clear"
    return "unclear"


# --- fixtures -----------------------------------------------------------------------------------


def build_fixtures(fx: Path) -> None:
    fx.mkdir(parents=True, exist_ok=True)
    if (fx / "ready").exists():
        return
    env = {"OMP_NUM_THREADS": "1"}
    steps = [
        ["collect", "--policy", "play", "--seeds", "0-2", "--max-steps", "12", "--out", str(fx / "play")],
        ["make-saqa", str(fx / "play"), "--out", str(fx / "saqa"), "--horizons", "3", "--max-horizon", "8",
         "--test-seeds", "2", "--no-progress"],
        ["make-saqa", str(fx / "play"), "--out", str(fx / "saqa_notest"), "--horizons", "2", "--max-horizon", "4",
         "--test-fraction", "0", "--no-progress"],
        ["train", "--saqa", str(fx / "saqa"), "--out", str(fx / "run"), "--config", str(fx / "cfg.yaml"),
         "--max-steps", "20", "--seed", "1"],
        ["eval", "--task", "reach_blue_cube", "--model", str(fx / "run"), "--seeds", "6000", "--max-steps", "4",
         "--horizon", "4", "--subchunk", "2", "--execute", "4", "--videos", "0", "--set", "iterations=1",
         "--set", "samples=4", "--set", "elites=2", "--out", str(fx / "eval"), "--no-progress"],
    ]
    (fx / "cfg.yaml").write_text("eval_every: 10\neval_rows: 128\nimages_per_batch: 4\n"
                                 "model: {d_model: 32, conv_channels: 32, head_hidden: 64}\n")
    for argv in steps:
        rc, so, se = run_case(argv, fx, env, 600)
        if rc != 0:
            raise SystemExit(f"fixture step failed: swmctl {' '.join(argv)}\n{se[-2000:]}")
    from PIL import Image

    from swmctl.data.store import TrajectoryStore

    ep = TrajectoryStore(fx / "play").load(0)
    Image.fromarray(ep.rgb[0]).save(fx / "frame.png")
    np.save(fx / "actions.npy", ep.actions[:6])
    np.save(fx / "proposal.npy", np.zeros((16, 2), np.float32))
    (fx / "ready").write_text("ok\n")


# --- corruptions of copied fixtures ---------------------------------------------------------------


def copy(fx: Path, name: str, to: Path) -> Path:
    dst = to / name
    shutil.copytree(fx / name, dst)
    return dst


def edit_json(path: Path, fn: Callable[[object], object]) -> None:
    path.write_text(json.dumps(fn(json.loads(path.read_text()))))


def write(path: Path, text: str | bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)


def truncate(path: Path, n: int) -> None:
    with open(path, "r+b") as f:
        f.truncate(n)


def set_key(key: str, value: object) -> Callable[[object], object]:
    def fn(d: object) -> object:
        assert isinstance(d, dict)
        return {**d, key: value}
    return fn


def drop_key(key: str) -> Callable[[object], object]:
    return lambda d: {k: v for k, v in d.items() if k != key}  # type: ignore[union-attr]


CKPT_CORRUPTIONS: dict[str, Callable[[Path], None]] = {
    "config.json empty": lambda c: write(c / "config.json", ""),
    "config.json invalid": lambda c: write(c / "config.json", "{not json"),
    "config.json a list": lambda c: write(c / "config.json", "[]"),
    "config.json d_model string": lambda c: edit_json(c / "config.json", set_key("d_model", "big")),
    "config.json d_model 0": lambda c: edit_json(c / "config.json", set_key("d_model", 0)),
    "config.json image_size string": lambda c: edit_json(c / "config.json", set_key("image_size", "90x160")),
    "config.json missing": lambda c: (c / "config.json").unlink(),
    "safetensors truncated": lambda c: truncate(c / "model.safetensors", 5000),
    "safetensors empty": lambda c: write(c / "model.safetensors", b""),
    "safetensors garbage": lambda c: write(c / "model.safetensors", os.urandom(4096)),
    "safetensors missing": lambda c: (c / "model.safetensors").unlink(),
    "tokenizer.json invalid": lambda c: write(c / "tokenizer.json", "{oops"),
    "tokenizer.json wrong structure": lambda c: write(c / "tokenizer.json", '{"x": 1}'),
    "tokenizer.json a list": lambda c: write(c / "tokenizer.json", "[1, 2]"),
    "tokenizer.json missing": lambda c: (c / "tokenizer.json").unlink(),
    "swm.json unknown world": lambda c: edit_json(c / "swm.json", set_key("world", "mars")),
    "swm.json a list": lambda c: write(c / "swm.json", "[]"),
    "swm.json image size bad": lambda c: edit_json(c / "swm.json", set_key("source_image_size", [180])),
    "swm.json unknown backbone": lambda c: edit_json(c / "swm.json", set_key("backbone", "gpt")),
    "action_stats wrong": lambda c: write(c / "action_stats.json", '{"low": "x"}'),
}

MANIFEST_CORRUPTIONS: dict[str, Callable[[Path], None]] = {
    "manifest empty": lambda c: write(c / "manifest.json", ""),
    "manifest a list": lambda c: write(c / "manifest.json", "[]"),
    "manifest {}": lambda c: write(c / "manifest.json", "{}"),
    "manifest no episodes": lambda c: edit_json(c / "manifest.json", drop_key("episodes")),
    "manifest episodes a list": lambda c: edit_json(c / "manifest.json", set_key("episodes", [])),
    "manifest entry missing file": lambda c: edit_json(
        c / "manifest.json", lambda d: {**d, "episodes": {k: {kk: vv for kk, vv in v.items() if kk != "file"}
                                                          for k, v in d["episodes"].items()}}),
    "manifest num_steps string": lambda c: edit_json(
        c / "manifest.json", lambda d: {**d, "episodes": {k: {**v, "num_steps": "x"} for k, v in d["episodes"].items()}}),
    "manifest unknown env": lambda c: edit_json(c / "manifest.json", lambda d: {**d, "config": {**d["config"], "env": "mars"}}),
    "manifest config a string": lambda c: edit_json(c / "manifest.json", set_key("config", "play")),
    "manifest shards not a list": lambda c: edit_json(c / "manifest.json", set_key("shards", 3)),
}

META_CORRUPTIONS: dict[str, Callable[[Path], None]] = {
    "meta.json empty": lambda c: write(c / "meta.json", ""),
    "meta.json a list": lambda c: write(c / "meta.json", "[]"),
    "meta.json {}": lambda c: write(c / "meta.json", "{}"),
    "meta.json no collections": lambda c: edit_json(c / "meta.json", drop_key("collections")),
    "meta.json collections a string": lambda c: edit_json(c / "meta.json", set_key("collections", "x")),
    "meta.json unknown world": lambda c: edit_json(
        c / "meta.json", lambda d: {**d, "collections": [{**x, "env": "mars"} for x in d["collections"]]}),
    "meta.json rows string": lambda c: edit_json(c / "meta.json", set_key("rows", "many")),
    "meta.json rows_by_split a list": lambda c: edit_json(c / "meta.json", set_key("rows_by_split", [1])),
}

STATE_CORRUPTIONS: dict[str, Callable[[Path], None]] = {
    "trainer_state truncated": lambda r: truncate(r / "trainer_state.pt", 100),
    "trainer_state empty": lambda r: write(r / "trainer_state.pt", b""),
    "trainer_state text": lambda r: write(r / "trainer_state.pt", "hello"),
    "trainer_state a list": lambda r: _torch_save([1, 2], r / "trainer_state.pt"),
    "trainer_state step string": lambda r: _torch_edit(r / "trainer_state.pt", "step", "ten"),
    "trainer_state optimizer missing": lambda r: _torch_edit(r / "trainer_state.pt", "optimizer", None),
    "trainer_state elapsed nan": lambda r: _torch_edit(r / "trainer_state.pt", "elapsed", float("nan")),
    "last/config.json empty": lambda r: write(r / "last" / "config.json", ""),
    "last/ safetensors truncated": lambda r: truncate(r / "last" / "model.safetensors", 3000),
}


def _torch_save(obj: object, path: Path) -> None:
    import torch

    torch.save(obj, path)


def _torch_edit(path: Path, key: str, value: object) -> None:
    import torch

    st = torch.load(path, weights_only=True)
    if value is None:
        st.pop(key)
    else:
        st[key] = value
    torch.save(st, path)


def _nan_state(c: Path) -> None:
    import h5py

    shard = sorted(c.glob("shard_*.hdf5"))[0]
    with h5py.File(shard, "r+") as f:
        d = f["data/demo_0/states/block_xy"]
        a = d[()]
        a[3] = np.nan
        d[...] = a


def _templates(root: Path, polarity: str | None = "maybe", drop_world: bool = False) -> None:
    src = Path(__file__).resolve().parents[1] / "templates" / "questions"
    dst = root / "tpl"
    shutil.copytree(src, dst)
    lt = dst / "langtable.yaml"
    if drop_world:
        lt.unlink()
        return
    text = lt.read_text()
    lt.write_text(text.replace("polarity: negative", f"polarity: {polarity}", 1))


# --- the cases ----------------------------------------------------------------------------------


def cases(fx: Path) -> list[Case]:
    C: list[Case] = []
    add = C.append
    play, saqa, run, ev = str(fx / "play"), str(fx / "saqa"), str(fx / "run"), str(fx / "eval")
    img, acts = str(fx / "frame.png"), str(fx / "actions.npy")
    q = "Did the red moon move?"
    bad_nums = ["0", "-1", NAN, INF, "-inf", "x", "1.5", "1e30"]

    # collect: numbers, options that do not apply, out folders, corrupt manifests
    base = ["collect", "--policy", "play", "--seeds", "0", "--max-steps", "5"]
    for v in ["0", "-1", "x", "1.5"]:
        add(Case("collect", "number", ["collect", "--policy", "play", "--seeds", "0", "--max-steps", v, "--out", "o"]))
    for opt in ("--workers", "--episodes-per-shard"):
        for v in ["0", "-1", "x"]:
            add(Case("collect", "number", [*base, opt, v, "--out", "o"]))
    for v in [NAN, INF, "-1", "x"]:
        add(Case("collect", "number", ["collect", "--policy", "noisy", "--task", "reach_blue_cube", "--seeds", "0",
                                       "--max-steps", "5", "--noise-scale", v, "--out", "o"]))
    for v in [NAN, "-0.1", "1.5", "x"]:
        add(Case("collect", "number", ["collect", "--policy", "noisy", "--task", "reach_blue_cube", "--seeds", "0",
                                       "--max-steps", "5", "--random-prob", v, "--out", "o"]))
    for v in ["", "5-1", "a", "-3", "1-", "0-99999999"]:
        add(Case("collect", "seeds", ["collect", "--policy", "play", "--seeds", v, "--max-steps", "5", "--out", "o"]))
    for opt in ("--branches", "--branch-every", "--branch-horizon"):  # counterfactual branches
        for v in ["0", "-1", "x", "1.5"]:
            with_k = [] if opt == "--branches" else ["--branches", "4"]
            add(Case("collect", "number", [*base, *with_k, opt, v, "--out", "o"]))
    for extra in (["--policy", "diffusion", "--task", "reach_blue_cube"],
                  ["--policy", "diffusion", "--task", "reach_blue_cube", "--policy-run", "nonexistent"],
                  ["--policy", "diffusion", "--task", "reach_blue_cube", "--policy-run", "run"]):
        add(Case("collect", "base-policy run", ["collect", *extra, "--seeds", "0", "--max-steps", "5", "--out", "o"],
                 lambda d: copy(fx, "run", d)))
    for extra in (["--policy", "random", "--noise-scale", "0.01"], ["--policy", "play", "--random-prob", "0.2"],
                  ["--policy", "random", "--policy-run", "run"],
                  ["--policy", "random", "--noise-scale", "0.01", "--random-prob", "0.1"],
                  ["--env", "ogbench", "--policy", "play", "--noise-scale", "0.1"]):
        add(Case("collect", "option does not apply", ["collect", *extra, "--seeds", "0", "--max-steps", "5", "--out", "o"]))
    for extra in (["--env", "mars", "--policy", "play"], ["--policy", "dance"], ["--policy", "expert"],
                  ["--policy", "expert", "--task", "fly_to_moon"], ["--env", "ogbench", "--policy", "dance"]):
        add(Case("collect", "unknown name", ["collect", *extra, "--seeds", "0", "--max-steps", "5", "--out", "o"]))
    add(Case("collect", "out path", [*base, "--out", "afile"], lambda d: write(d / "afile", "x")))
    add(Case("collect", "out path", [*base, "--out", "afile/sub"], lambda d: write(d / "afile", "x")))
    add(Case("collect", "other tool's folder", [*base, "--out", "run"], lambda d: copy(fx, "run", d)))
    add(Case("collect", "other tool's folder", [*base, "--out", "saqa"], lambda d: copy(fx, "saqa", d)))
    add(Case("collect", "other tool's folder", [*base, "--out", "eval"], lambda d: copy(fx, "eval", d)))
    add(Case("collect", "other tool's folder", [*base, "--out", "run/best"], lambda d: copy(fx, "run", d)))
    add(Case("collect", "data loss", [*base, "--out", "play"],
             lambda d: (copy(fx, "play", d), (d / "play" / "manifest.json").unlink())))
    add(Case("collect", "different collection", ["collect", "--policy", "random", "--seeds", "0", "--max-steps", "12",
                                                 "--out", "play"], lambda d: copy(fx, "play", d)))
    for name, fn in MANIFEST_CORRUPTIONS.items():
        add(Case("collect", f"corrupt manifest: {name}", ["collect", "--policy", "play", "--seeds", "0-2", "--max-steps",
                                                         "12", "--out", "play"], lambda d, fn=fn: fn(copy(fx, "play", d))))

    # make-saqa
    base = ["make-saqa", play, "--no-progress"]
    for opt, vals in (("--horizons", ["0", "-1", "x"]), ("--max-horizon", ["-1", "x"]), ("--seed", ["-1", "x", "1e30"]),
                      ("--per-family", ["0", "-2"]), ("--test-fraction", ["-0.1", "1.5", NAN, INF, "x"])):
        for v in vals:
            add(Case("make-saqa", "number", [*base, "--out", "s", opt, v]))
    for v in ["900-910", "x", "5-1", ""]:
        add(Case("make-saqa", "test seeds", [*base, "--out", "s", "--test-seeds", v]))
    add(Case("make-saqa", "options", [*base, "--out", "s", "--test-seeds", "1", "--test-fraction", "0.2"]))
    add(Case("make-saqa", "options", [*base, "--out", "s", "--stats", "--stats-split", "bogus"]))
    add(Case("make-saqa", "options", ["make-saqa", "--out", "s"]))
    add(Case("make-saqa", "options", ["make-saqa", play]))
    add(Case("make-saqa", "input folder", ["make-saqa", "nope", "--out", "s", "--no-progress"]))
    add(Case("make-saqa", "input folder", ["make-saqa", "afile", "--out", "s", "--no-progress"],
             lambda d: write(d / "afile", "x")))
    add(Case("make-saqa", "input folder", ["make-saqa", saqa, "--out", "s", "--no-progress"]))
    add(Case("make-saqa", "input folder", ["make-saqa", run, "--out", "s", "--no-progress"]))
    add(Case("make-saqa", "input folder", ["make-saqa", play, play, "--out", "s", "--no-progress"]))
    add(Case("make-saqa", "mixed worlds", ["make-saqa", play, "og", "--out", "s", "--no-progress"],
             lambda d: (shutil.copytree(fx / "play", d / "og"),
                        edit_json(d / "og" / "manifest.json",
                                  lambda m: {**m, "env": "ogbench", "config": {**m["config"], "env": "ogbench"}}))))
    add(Case("make-saqa", "NaN states", ["make-saqa", "play", "--out", "s", "--no-progress"],
             lambda d: _nan_state(copy(fx, "play", d))))
    add(Case("make-saqa", "template polarity", [*base, "--out", "s"], lambda d: _templates(d, "maybe"),
             env={"SWMCTL_QUESTION_TEMPLATES": "tpl"}))
    add(Case("make-saqa", "template polarity", [*base, "--out", "s"], lambda d: _templates(d, "true"),
             env={"SWMCTL_QUESTION_TEMPLATES": "tpl"}))
    add(Case("make-saqa", "template polarity", [*base, "--out", "s"], lambda d: _templates(d, "Negative"),
             env={"SWMCTL_QUESTION_TEMPLATES": "tpl"}))
    add(Case("make-saqa", "templates folder", [*base, "--out", "s"], lambda d: _templates(d, drop_world=True),
             env={"SWMCTL_QUESTION_TEMPLATES": "tpl"}))
    add(Case("make-saqa", "templates folder", [*base, "--out", "s"], env={"SWMCTL_QUESTION_TEMPLATES": "nope"}))
    for name, fn in MANIFEST_CORRUPTIONS.items():
        add(Case("make-saqa", f"corrupt manifest: {name}", ["make-saqa", "play", "--out", "s", "--no-progress"],
                 lambda d, fn=fn: fn(copy(fx, "play", d))))
    add(Case("make-saqa", "out path", [*base, "--out", "afile"], lambda d: write(d / "afile", "x")))
    add(Case("make-saqa", "out path", [*base, "--out", "afile/sub"], lambda d: write(d / "afile", "x")))
    add(Case("make-saqa", "other tool's folder", ["make-saqa", play, "--out", "play2", "--no-progress"],
             lambda d: copy(fx, "play", d).rename(d / "play2")))
    add(Case("make-saqa", "other tool's folder", [*base, "--out", "run"], lambda d: copy(fx, "run", d)))
    add(Case("make-saqa", "other tool's folder", [*base, "--out", "eval"], lambda d: copy(fx, "eval", d)))
    add(Case("make-saqa", "other tool's folder", ["make-saqa", "play", "--out", "play", "--no-progress"],
             lambda d: copy(fx, "play", d)))
    for name, fn in META_CORRUPTIONS.items():
        add(Case("make-saqa", f"corrupt meta: {name}", ["make-saqa", "--stats", "--out", "saqa"],
                 lambda d, fn=fn: fn(copy(fx, "saqa", d))))

    # train
    tb = ["train", "--saqa", saqa, "--out", "r", "--max-steps", "5", "--config", "c.yaml"]
    tiny = "eval_rows: 64\nimages_per_batch: 2\nmodel: {d_model: 32, conv_channels: 32, head_hidden: 64}\n"
    add_cfg = lambda text: (lambda d: write(d / "c.yaml", text))  # noqa: E731
    for v in bad_nums[:6]:
        add(Case("train", "number", [*tb, "--max-minutes", v], add_cfg(tiny)))
    for v in ["0", "-1", "x"]:
        add(Case("train", "number", ["train", "--saqa", saqa, "--out", "r", "--max-steps", v]))
    for v in ["-1", "x"]:
        add(Case("train", "number", [*tb, "--seed", v], add_cfg(tiny)))
    for text in ["lr: fast\n", "model: 5\n", "model: {bogus: 1}\n", "bogus: 1\n", "eval_every: 0\n",
                 "images_per_batch: -1\n", "lr: .nan\n", "lr: -1\n", "max_minutes: .inf\n", "max_minutes: .nan\n",
                 "eval_every: 2.5\n", "model: {d_model: x}\n", "model: {d_model: 0}\n", "model: [1, 2]\n",
                 "warmup_steps: -1\n", "threads: -1\n", "threads: two\n", "checkpoint_minutes: 0\n",
                 "first_checkpoint_minutes: .nan\n", "seed: -5\n", "aux_weight: -1\n", "grad_clip: yes\n",
                 "eval_rows: 1e9x\n", "{not yaml\n", "- a list\n", "model: {image_size: 5}\n", "weight_decay: .inf\n",
                 "questions_per_image: 0\n"]:
        add(Case("train", "config", [*tb], add_cfg(text)))
    add(Case("train", "config", ["train", "--saqa", saqa, "--out", "r", "--config", "nope.yaml"]))
    add(Case("train", "config", ["train", "--saqa", saqa, "--out", "r", "--config", "cdir"],
             lambda d: (d / "cdir").mkdir()))
    for name, fn in META_CORRUPTIONS.items():
        add(Case("train", f"corrupt meta: {name}", ["train", "--saqa", "saqa", "--out", "r", "--max-steps", "5"],
                 lambda d, fn=fn: fn(copy(fx, "saqa", d))))
    add(Case("train", "input folder", ["train", "--saqa", "nope", "--out", "r"]))
    add(Case("train", "input folder", ["train", "--saqa", play, "--out", "r"]))
    add(Case("train", "empty test split", [*tb[:-2], "--config", "c.yaml"] and
             ["train", "--saqa", str(fx / "saqa_notest"), "--out", "r", "--max-steps", "5", "--config", "c.yaml"],
             add_cfg(tiny)))
    add(Case("train", "out path", ["train", "--saqa", saqa, "--out", "afile", "--max-steps", "5"],
             lambda d: write(d / "afile", "x")))
    add(Case("train", "out path", ["train", "--saqa", saqa, "--out", "afile/sub", "--max-steps", "5"],
             lambda d: write(d / "afile", "x")))
    for other in ("play", "saqa", "eval"):
        add(Case("train", "other tool's folder", ["train", "--saqa", saqa, "--out", other, "--max-steps", "5"],
                 lambda d, o=other: copy(fx, o, d)))
    for name, fn in STATE_CORRUPTIONS.items():
        add(Case("train", f"resume: {name}", ["train", "--saqa", saqa, "--out", "run", "--config", str(fx / "cfg.yaml"),
                                              "--max-steps", "40", "--seed", "1"], lambda d, fn=fn: fn(copy(fx, "run", d))))
    add(Case("train", "resume: other backbone", ["train", "--saqa", saqa, "--out", "run", "--lora", "--max-steps", "40"],
             lambda d: copy(fx, "run", d)))
    add(Case("train", "options", ["train", "--kind", "dance"]))
    add(Case("train", "options", ["train", "--out", "r"]))
    add(Case("train", "options", ["train", "--saqa", saqa, "--out", "r", "--base-model", "nope"]))
    for name, fn in list(CKPT_CORRUPTIONS.items())[:12]:
        add(Case("train", f"eval-only checkpoint: {name}", ["train", "--eval-only", "--model", "run", "--saqa", saqa],
                 lambda d, fn=fn: fn(copy(fx, "run", d) / "best")))
    add(Case("train", "eval-only other world", ["train", "--eval-only", "--model", "run", "--saqa", saqa],
             lambda d: edit_json(copy(fx, "run", d) / "best" / "swm.json", set_key("world", "ogbench"))))
    add(Case("train", "eval-only empty test split", ["train", "--eval-only", "--model", run, "--saqa",
                                                     str(fx / "saqa_notest")]))
    add(Case("train", "eval-only", ["train", "--eval-only", "--saqa", saqa]))
    pb = ["train", "--kind", "policy", "--data", play, "--task", "reach_blue_cube", "--max-steps", "2"]
    add(Case("train", "policy", ["train", "--kind", "policy", "--data", "nope", "--task", "reach_blue_cube", "--out", "p"]))
    add(Case("train", "policy", ["train", "--kind", "policy", "--data", play, "--out", "p"]))
    for text in ["lr: fast\n", "model: 5\n", "model: {bogus: 1}\n", "batch_size: 0\n", "betas: [0.9]\n",
                 "model: {down_dims: x}\n", "max_minutes: .nan\n", "device: tpu\n"]:
        add(Case("train", "policy config", [*pb, "--out", "p", "--config", "c.yaml"], add_cfg(text)))
    for v in [NAN, INF, "-1"]:
        add(Case("train", "policy number", [*pb, "--out", "p", "--max-minutes", v]))
    add(Case("train", "policy out path", [*pb, "--out", "afile"], lambda d: write(d / "afile", "x")))
    add(Case("train", "policy other tool's folder", [*pb, "--out", "saqa"], lambda d: copy(fx, "saqa", d)))

    # ask
    ab = ["ask", img, q, "--model", run]
    for name, fn in CKPT_CORRUPTIONS.items():
        add(Case("ask", f"checkpoint: {name}", ["ask", img, q, "--model", "run"],
                 lambda d, fn=fn: fn(copy(fx, "run", d) / "best")))
    add(Case("ask", "checkpoint", ["ask", img, q, "--model", "nope"]))
    add(Case("ask", "checkpoint", ["ask", img, q, "--world", "mars"]))
    add(Case("ask", "checkpoint", ["ask", img, q, "--world", "langtable", "--model", "run"]))
    add(Case("ask", "checkpoint", ["ask", img, q], env={"SWMCTL_PRETRAINED": "nope"}))
    add(Case("ask", "checkpoint", ["ask", img, q, "--model", play]))
    add(Case("ask", "checkpoint", ["ask", img, q, "--model", "run"],
             lambda d: [shutil.rmtree(r / s) for r in [copy(fx, "run", d)] for s in ("best", "last")]))
    acts_cases = {
        "nan": np.full((4, 2), np.nan, np.float32), "inf": np.full((4, 2), np.inf, np.float32),
        "1e30": np.full((4, 2), 1e30, np.float32), "out of bounds": np.full((4, 2), 0.5, np.float32),
        "3-D": np.zeros((2, 4, 2), np.float32), "empty": np.zeros((0, 2), np.float32),
        "wrong dim": np.zeros((4, 3), np.float32), "strings": np.array([["a", "b"]]), "scalar": np.float32(0.01),
        "bool": np.zeros((4, 2), bool),
    }
    for name, arr in acts_cases.items():
        add(Case("ask", f"actions: {name}", [*ab, "--actions", "a.npy"], lambda d, a=arr: np.save(d / "a.npy", a)))
    add(Case("ask", "actions: npz", [*ab, "--actions", "a.npz"],
             lambda d: np.savez(d / "a.npz", a=np.zeros((4, 2), np.float32))))
    add(Case("ask", "actions: text", [*ab, "--actions", "a.npy"], lambda d: write(d / "a.npy", "0.1 0.2\n")))
    add(Case("ask", "actions: pickle", [*ab, "--actions", "a.npy"],
             lambda d: np.save(d / "a.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)))
    add(Case("ask", "actions: truncated", [*ab, "--actions", "a.npy"],
             lambda d: (np.save(d / "a.npy", np.zeros((64, 2), np.float32)), truncate(d / "a.npy", 100))))
    add(Case("ask", "actions: missing", [*ab, "--actions", "nope.npy"]))
    add(Case("ask", "actions: folder", [*ab, "--actions", "adir"], lambda d: (d / "adir").mkdir()))
    for mode, name in (("I;16", "i.png"), ("CMYK", "i.jpg"), ("I", "i.tif"), ("F", "i.tif")):
        add(Case("ask", f"image mode {mode}", ["ask", name, q, "--model", run],
                 lambda d, m=mode, n=name: _fx_image(fx, d / n, m)))
    for mode in ("L", "RGBA", "LA", "P"):
        add(Case("ask", f"image mode {mode}", ["ask", "i.png", q, "--model", run],
                 lambda d, m=mode: _fx_image(fx, d / "i.png", m), expect="note"))
    add(Case("ask", "image", ["ask", "nope.png", q, "--model", run]))
    add(Case("ask", "image", ["ask", "i.png", q, "--model", run], lambda d: write(d / "i.png", "not a png")))
    add(Case("ask", "image", ["ask", "i.png", q, "--model", run], lambda d: (d / "i.png").mkdir()))
    add(Case("ask", "image", ["ask", "i.png", q, "--model", run], lambda d: _fx_image(fx, d / "i.png", "RGB", (10, 10))))
    add(Case("ask", "image", ["ask", "i.png", q, "--model", run],
             lambda d: (write(d / "i.png", (fx / "frame.png").read_bytes()), truncate(d / "i.png", 200))))
    add(Case("ask", "usage", ["ask", img, "--model", run]))
    add(Case("ask", "usage", ["ask", "--model", run]))

    # plan
    pl = ["plan", "--model", run, "--task", "reach_blue_cube", "--image", img, "--set", "iterations=1",
          "--set", "samples=4", "--set", "elites=2"]
    for opt, vals in (("--horizon", ["0", "-1", "x"]), ("--subchunk", ["0", "17", "-1"]), ("--subgoal", ["0", "9", "-1"]),
                      ("--seed", ["-1", "x"])):
        for v in vals:
            add(Case("plan", "number", [*pl, opt, v, "--out", "p.npy"]))
    for s in ["iterations=nan", "iterations=0", "iterations=x", "iterations=1.5", "samples=-1", "temperature=nan",
              "temperature=inf", "temperature=0", "bogus=1", "noequals", "=3", "elites=100", "init_std=-1",
              "std_min=nan", "std_max=1e400", "samples=[1,2]", "temperature=true"]:
        add(Case("plan", "planner setting", [*pl, "--set", s, "--out", "p.npy"]))
    gp = ["plan", "--model", run, "--task", "reach_blue_cube", "--image", img, "--planner", "gradient"]
    for s in ["lr=0", "lr=nan", "clip=-1", "iterations=0", "iterations=2.5", "lr=fast", "samples=4"]:
        add(Case("plan", "planner setting", [*gp, "--set", s, "--out", "p.npy"]))
    add(Case("plan", "planner", [*pl, "--planner", "bogus", "--out", "p.npy"]))
    add(Case("plan", "task", ["plan", "--model", run, "--task", "fly", "--image", img, "--out", "p.npy"]))
    add(Case("plan", "out path", [*pl, "--out", "play/manifest.json"], lambda d: copy(fx, "play", d)))
    add(Case("plan", "out path", [*pl, "--out", "play/plan.npy"], lambda d: copy(fx, "play", d)))
    add(Case("plan", "out path", [*pl, "--out", "saqa/plan.npy"], lambda d: copy(fx, "saqa", d)))
    add(Case("plan", "out path", [*pl, "--out", "odir.npy"], lambda d: (d / "odir.npy").mkdir()))
    add(Case("plan", "out path", [*pl, "--out", "afile/p.npy"], lambda d: write(d / "afile", "x")))
    add(Case("plan", "out path", [*pl, "--out", "p.txt"]))
    add(Case("plan", "out path", [*pl, "--out", "notes.npy"], lambda d: write(d / "notes.npy", "my notes")))
    for name, arr in (("nan", np.full((16, 2), np.nan, np.float32)), ("1e30", np.full((16, 2), 1e30, np.float32)),
                      ("shape", np.zeros((8, 2), np.float32)), ("3-D", np.zeros((1, 16, 2), np.float32))):
        add(Case("plan", f"proposal: {name}", [*pl, "--proposal", "a.npy", "--out", "p.npy"],
                 lambda d, a=arr: np.save(d / "a.npy", a)))
    add(Case("plan", "proposal: npz", [*pl, "--proposal", "a.npz", "--out", "p.npy"],
             lambda d: np.savez(d / "a.npz", np.zeros((16, 2)))))
    for name, fn in list(CKPT_CORRUPTIONS.items())[::2]:
        add(Case("plan", f"checkpoint: {name}", ["plan", "--model", "run", "--task", "reach_blue_cube", "--image", img,
                                                 "--out", "p.npy"], lambda d, fn=fn: fn(copy(fx, "run", d) / "best")))
    add(Case("plan", "image", ["plan", "--model", run, "--task", "reach_blue_cube", "--image", "nope.png"]))

    # eval
    eb = ["eval", "--task", "reach_blue_cube", "--model", run, "--seeds", "6000", "--max-steps", "4", "--horizon", "4",
          "--subchunk", "2", "--execute", "4", "--videos", "0", "--no-progress", "--set", "iterations=1",
          "--set", "samples=4", "--set", "elites=2"]
    for opt, vals in (("--max-steps", ["0", "-1", "x"]), ("--proposals", ["0", "-1", "2"]),
                      ("--execute", ["0", "5", "-1"]), ("--horizon", ["0", "-4"]), ("--subchunk", ["0", "5"]),
                      ("--workers", ["0"]), ("--videos", ["-1"]), ("--seeds", ["", "x", "9-1"])):
        for v in vals:
            add(Case("eval", "number", [*eb, opt, v, "--out", "e"]))
    for s in ["iterations=nan", "samples=0", "temperature=inf", "bogus=1", "elites=x"]:
        add(Case("eval", "planner setting", [*eb, "--set", s, "--out", "e"]))
    add(Case("eval", "option does not apply", ["eval", "--task", "reach_blue_cube", "--model", run, "--planner", "none",
                                               "--set", "iterations=2", "--out", "e", "--no-progress"]))
    add(Case("eval", "names", [*eb, "--task", "fly", "--out", "e"]))
    add(Case("eval", "names", [*eb, "--planner", "bogus", "--out", "e"]))
    # without --model the shipped model plans (a valid command); with no shipped set it is an error
    add(Case("eval", "names", ["eval", "--task", "reach_blue_cube", "--no-progress"], env={"SWMCTL_PRETRAINED": "nope"}))
    add(Case("eval", "names", ["eval", "--task", "reach_blue_cube", "--policy", "nope", "--no-progress"]))
    add(Case("eval", "out path", [*eb, "--out", "afile"], lambda d: write(d / "afile", "x")))
    add(Case("eval", "out path", [*eb, "--out", "afile/e"], lambda d: write(d / "afile", "x")))
    for other in ("play", "saqa", "run"):
        add(Case("eval", "other tool's folder", [*eb, "--out", other], lambda d, o=other: copy(fx, o, d)))
    for name, text in (("plans string", {"plans": "x"}), ("success string", {"success": "yes"}),
                       ("seed missing", {"seed": None}), ("wall_s null", {"wall_s": None}),
                       ("steps negative", {"steps": -3}), ("seed other", {"seed": 7})):
        def setup(d: Path, upd=text) -> None:
            e = copy(fx, "eval", d)
            p = next((e / "episodes").glob("seed_*.json"))
            rec = json.loads(p.read_text())
            for k, v in upd.items():
                if v is None:
                    rec.pop(k)
                else:
                    rec[k] = v
            p.write_text(json.dumps(rec))
        add(Case("eval", f"resume: episode {name}", [*eb, "--out", "eval"], setup))
    for name, body in (("empty", ""), ("a list", "[]"), ("invalid", "{x")):
        add(Case("eval", f"resume: episode file {name}", [*eb, "--out", "eval"],
                 lambda d, b=body: write(next((copy(fx, "eval", d) / "episodes").glob("seed_*.json")), b)))
        add(Case("eval", f"resume: eval_config.json {name}", [*eb, "--out", "eval"],
                 lambda d, b=body: write(copy(fx, "eval", d) / "eval_config.json", b)))
    add(Case("eval", "resume: other settings", [*eb, "--set", "iterations=2", "--out", "eval"],
             lambda d: copy(fx, "eval", d)))
    for name, fn in list(CKPT_CORRUPTIONS.items())[1::2]:
        add(Case("eval", f"checkpoint: {name}", [*eb[:4], "run", *eb[5:], "--out", "e"],
                 lambda d, fn=fn: fn(copy(fx, "run", d) / "best")))

    # bench-speed
    for extra in (["--world", "mars"], ["--repeats", "0"], ["--repeats", "-1"], ["--repeats", "x"],
                  ["--task", "fly"], ["--model", "nope"], ["--model", play], ["--world", "langtable", "--task", "reach_red"]):
        add(Case("bench-speed", "options", ["bench-speed", *extra]))
    for name, fn in list(CKPT_CORRUPTIONS.items())[::3]:
        add(Case("bench-speed", f"checkpoint: {name}", ["bench-speed", "--model", "run", "--repeats", "1"],
                 lambda d, fn=fn: fn(copy(fx, "run", d) / "best")))
    return C


def _fx_image(fx: Path, path: Path, mode: str, size: tuple[int, int] | None = None) -> None:
    from PIL import Image

    im = Image.open(fx / "frame.png")
    if size is not None:
        im = im.resize(size)
    if mode == "I;16":
        im = Image.fromarray((np.asarray(im.convert("L")).astype(np.uint16) * 256))
    elif mode in ("I", "F"):
        im = im.convert("L").convert(mode)
    else:
        im = im.convert(mode)
    im.save(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/swmctl_fuzz"))
    ap.add_argument("--only", default=None, help="one subcommand")
    ap.add_argument("--json", type=Path, default=None, help="write the per-case results here")
    ap.add_argument("--timeout", type=float, default=180)
    ap.add_argument("-v", "--verbose", action="store_true", help="print every case that is not clear")
    a = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch  # noqa: F401  (imported once here: every forked case then starts fast)
    import transformers  # noqa: F401

    import swmctl.cli  # noqa: F401
    import swmctl.model.train  # noqa: F401

    fx = a.work / "fx"
    build_fixtures(fx)
    all_cases = [c for c in cases(fx) if a.only in (None, c.cmd)]
    results = []
    per_cmd: dict[str, Counter] = defaultdict(Counter)
    t0 = time.time()
    for i, c in enumerate(all_cases):
        d = a.work / "cases" / f"{i:04d}"
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        if c.setup is not None:
            c.setup(d)
        before = snapshot([fx, d])
        rc, so, se = run_case(c.args, d, c.env, a.timeout)
        after = snapshot([fx, d])
        changed = sorted(p for p in before if after.get(p) != before[p])
        verdict = classify(rc, se, c.expect)
        per_cmd[c.cmd][verdict] += 1
        per_cmd[c.cmd]["changed"] += bool(changed)
        per_cmd[c.cmd]["total"] += 1
        last = [ln for ln in se.splitlines() if ln.strip()][-1:] or [""]
        results.append({"i": i, "cmd": c.cmd, "class": c.klass, "args": c.args, "rc": rc, "verdict": verdict,
                        "changed": changed, "stderr_last": last[0][:300]})
        if a.verbose and (verdict not in ("clear", "noted") or changed):
            print(f"[{verdict}{' CHANGED ' + ','.join(changed) if changed else ''}] {c.cmd} / {c.klass}: "
                  f"{' '.join(c.args)[:200]}\n    rc={rc} {se.strip()[-400:]}", flush=True)
        shutil.rmtree(d, ignore_errors=True)
    total = Counter()
    for cnt in per_cmd.values():
        total.update(cnt)
    cols = ("total", "clear", "noted", "traceback", "silent", "unclear", "changed")
    print(f"\n{len(all_cases)} bad inputs in {time.time() - t0:.0f} s")
    print(f"{'subcommand':12s} " + " ".join(f"{c:>9s}" for c in cols))
    for cmd, cnt in per_cmd.items():
        print(f"{cmd:12s} " + " ".join(f"{cnt[c]:9d}" for c in cols))
    print(f"{'all':12s} " + " ".join(f"{total[c]:9d}" for c in cols))
    if a.json is not None:
        a.json.write_text(json.dumps({"per_command": {k: dict(v) for k, v in per_cmd.items()}, "total": dict(total),
                                      "cases": results}, indent=1))


if __name__ == "__main__":
    main()
