"""swmctl report: the page over a tiny eval folder and a tiny training run, loaded by headless
Chromium from disk; every image and video it references exists; bad inputs are one-line errors."""

import json
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest

from swmctl.errors import SwmctlError
from swmctl.evaluation import evaluate
from swmctl.model.metrics import RankReport
from swmctl.model.train import TrainConfig, eval_only, train
from swmctl.report import collect_inputs, write_report
from test_evaluation import _cfg, tiny_model  # noqa: F401  (a fixture)
from test_model_train import TINY, saqa  # noqa: F401  (a fixture)


@pytest.fixture(scope="module")
def evals(tiny_model, tmp_path_factory):
    root = tmp_path_factory.mktemp("evals")
    evaluate(_cfg(tiny_model, seeds=(6000, 6001)), root / "ev_mppi", videos=1)
    evaluate(_cfg(tiny_model, seeds=(6002,), planner="gradient", planner_settings={"iterations": 1}), root / "ev_grad")
    return root


@pytest.fixture(scope="module")
def run(saqa, tmp_path_factory):
    root = tmp_path_factory.mktemp("run")
    cfg = TrainConfig(max_steps=6, eval_every=3, eval_rows=64, images_per_batch=2, questions_per_image=8,
                      warmup_steps=1, model=TINY)
    train(saqa, root / "run", cfg)
    reports = {k: v.to_dict() for k, v in eval_only(root / "run" / "best", saqa, max_rows=64).items()}
    # the tiny dataset has no branches: add a ranking report as --eval-only prints one
    reports["test ranking"] = RankReport(groups=3, rows=12, auc={"touching": 0.75}, pairs={"touching": 8},
                                         accuracy={"touching": 0.6, "all": 0.6},
                                         shuffled_accuracy={"touching": 0.5, "all": 0.5}).to_dict()
    (root / "eval_only.json").write_text(json.dumps(reports, indent=2))
    return root


class Refs(HTMLParser):
    """The src / href of every img, video and link on a page."""

    def __init__(self):
        super().__init__()
        self.refs: list[tuple[str, str]] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("src", "href"):
            if tag in ("img", "video", "source", "a") and a.get(key):
                self.refs.append((tag, a[key]))


def page_refs(page: Path) -> list[tuple[str, str]]:
    p = Refs()
    p.feed(page.read_text())
    return p.refs


def chromium() -> str | None:
    return next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)


def screenshot(page: Path, png: Path, size: str = "1200,2400") -> np.ndarray:
    from PIL import Image

    exe = chromium()
    r = subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                        f"--window-size={size}", f"--screenshot={png}", page.resolve().as_uri()],
                       capture_output=True, text=True, timeout=600)
    assert png.is_file(), r.stderr[-2000:]
    return np.asarray(Image.open(png).convert("RGB"))


def test_report_over_evals_a_run_and_eval_only_json(evals, run, tmp_path):
    out = tmp_path / "pages" / "report.html"
    write_report([evals / "ev_mppi", evals / "ev_grad", run / "run", run / "eval_only.json"], out)
    text = out.read_text()
    assert text.startswith("<!DOCTYPE html>") and "http://" not in text and "https://" not in text
    for needle in ("95% CI (Wilson)", "ev_mppi", "ev_grad", "value gain", "<video controls", "accuracy by family",
                   "within-start AUC", "touching", "world model", "config.yaml"):
        assert needle in text, needle
    refs = page_refs(out)
    imgs = [src for tag, src in refs if tag == "img"]
    # success bars, value gain, plan time, accuracy, training curves
    assert len(imgs) == 5 and all(s.startswith("data:image/png;base64,") for s in imgs)
    files = [src for tag, src in refs if not src.startswith(("data:", "#"))]
    assert any(f.endswith("seed_6000.mp4") for f in files)
    for f in files:
        assert not Path(unquote(f)).is_absolute() and (out.parent / unquote(f)).is_file(), f
    # the per-episode table has one row per episode of each folder
    assert text.count("<td class=ok>") + text.count("<td class=fail>") == 3


def test_chromium_renders_the_page_from_disk(evals, run, tmp_path):
    if chromium() is None:
        pytest.skip("no chromium binary on PATH (Debian: apt-get install chromium; scripts/install.sh does it as root)")
    out = tmp_path / "report.html"
    write_report([evals / "ev_mppi", run / "run"], out)
    shot = screenshot(out, tmp_path / "shot.png")
    assert shot.shape[0] > 100 and len(np.unique(shot.reshape(-1, 3), axis=0)) > 50  # not blank


def test_eval_writes_its_report_unless_told_not_to(tiny_model, tmp_path):
    args = [sys.executable, "-m", "swmctl", "eval", "--task", "reach_blue_cube", "--model", str(tiny_model),
            "--seeds", "6000", "--max-steps", "4", "--set", "iterations=1", "--set", "samples=4",
            "--set", "elites=2", "--videos", "1", "--no-progress"]
    r = subprocess.run(args + ["--out", str(tmp_path / "a")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "a" / "report.html").is_file() and "report:" in r.stdout
    assert "videos/seed_6000.mp4" in (tmp_path / "a" / "report.html").read_text()
    r = subprocess.run(args + ["--out", str(tmp_path / "b"), "--no-report"], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0 and not (tmp_path / "b" / "report.html").exists(), r.stderr


def test_report_command_writes_the_page(evals, tmp_path):
    r = subprocess.run([sys.executable, "-m", "swmctl", "report", str(evals / "ev_grad"), "--out",
                        str(tmp_path / "r.html")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and "ev_grad" in (tmp_path / "r.html").read_text()


@pytest.mark.parametrize("case, message", [
    ("empty_folder", "neither an eval folder"), ("missing", "no such file or folder"), ("none", "usage"),
    ("other_json", "--eval-only --json"), ("broken_json", "malformed JSON"), ("out_is_folder", "is a folder"),
])
def test_bad_inputs_are_one_line_exit_2(evals, tmp_path, case, message):
    args = {"empty_folder": [tmp_path], "missing": [tmp_path / "nope"], "none": [],
            "other_json": [tmp_path / "x.json"], "broken_json": [tmp_path / "x.json"],
            "out_is_folder": [evals / "ev_grad"]}[case]
    (tmp_path / "x.json").write_text('{"accuracy": 1}' if case == "other_json" else "{oops")
    out = tmp_path if case == "out_is_folder" else tmp_path / "r.html"
    with pytest.raises(SwmctlError, match=message):
        write_report(args, out)
    r = subprocess.run([sys.executable, "-m", "swmctl", "report", *map(str, args), "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and message in lines[0], r.stderr
    assert not (tmp_path / "r.html").exists()


def test_collect_reads_an_unfinished_eval_and_a_policy_run(evals, tmp_path):
    ev = tmp_path / "ev"
    shutil.copytree(evals / "ev_mppi", ev)
    (ev / "eval_info.json").unlink()  # interrupted before the summary: the episodes so far still show
    (ev / "episodes" / "seed_6001.json").unlink()
    pol = tmp_path / "pol"
    (pol / "best").mkdir(parents=True)
    (pol / "config.yaml").write_text("task: push_red_moon_to_blue_cube\ndata: [d]\n")
    (pol / "log.jsonl").write_text('{"step": 5, "loss": 0.9, "val_loss": 0.8}\n{"step": 10, "loss": 0.5, "val_l')
    inputs = collect_inputs([ev, pol])
    assert [int(r["seed"]) for r in inputs.evals[0].episodes] == [6000] and 6000 in inputs.evals[0].videos
    assert inputs.runs[0].kind == "policy" and [r["step"] for r in inputs.runs[0].log] == [5]  # torn last line
    page = write_report([ev, pol], tmp_path / "r.html").read_text()
    assert "base policy (push_red_moon_to_blue_cube)" in page and "held-out loss" in page
