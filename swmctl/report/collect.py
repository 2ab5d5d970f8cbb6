"""Read the report's inputs into typed records: eval folders, training runs, eval-only JSON files.

Every input is recognised by the files its command writes (``swmctl eval``: eval_info.json /
eval_config.json and episodes/; ``swmctl train``: log.jsonl, config.yaml, best/; ``swmctl train
--eval-only --json``: a JSON object of QA and ranking reports). Anything else is a one-line
:class:`~swmctl.errors.SwmctlError`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from swmctl.errors import SwmctlError
from swmctl.evaluation.intervals import wilson_interval
from swmctl.evaluation.runner import CONFIG, EPISODES, INFO, VIDEOS


@dataclass
class EvalRun:
    """One ``swmctl eval`` output folder."""

    folder: Path
    config: dict[str, Any]
    episodes: list[dict[str, Any]]  # the per-episode records, by seed
    videos: dict[int, Path] = field(default_factory=dict)  # seed -> mp4 on disk

    @property
    def label(self) -> str:
        c = self.config
        agent = (c.get("planner") or "policy") + (" + policy" if c.get("planner") and c.get("policy") else "")
        return f"{c.get('task', '?')}{' (ood)' if c.get('ood') else ''} / {agent}"

    @property
    def successes(self) -> int:
        return sum(bool(r.get("success")) for r in self.episodes)

    def interval(self) -> tuple[float, float]:
        """95% Wilson interval of the success rate (fractions)."""
        return wilson_interval(self.successes, len(self.episodes))


@dataclass
class TrainRun:
    """One ``swmctl train`` run folder: the world model (``kind='swm'``) or a base policy."""

    folder: Path
    kind: str
    config: dict[str, Any]
    log: list[dict[str, Any]]
    card: str | None  # best/README.md (the model card), if written


@dataclass
class EvalOnly:
    """The JSON printed by ``swmctl train --eval-only --json``: split name -> report dict."""

    path: Path
    qa: dict[str, dict[str, Any]]  # "test", "ood": QAReport.to_dict()
    ranking: dict[str, dict[str, Any]]  # "test ranking", ...: RankReport.to_dict()


@dataclass
class ReportInputs:
    evals: list[EvalRun] = field(default_factory=list)
    runs: list[TrainRun] = field(default_factory=list)
    eval_only: list[EvalOnly] = field(default_factory=list)


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise SwmctlError(f"cannot read {path}: {e.strerror}") from None
    except ValueError as e:
        raise SwmctlError(f"malformed JSON in {path}: {e}") from None


def read_eval(folder: Path) -> EvalRun:
    """An eval folder; an unfinished one (no eval_info.json yet) shows the episodes done so far."""
    info = _read_json(folder / INFO) if (folder / INFO).is_file() else None
    config = info["config"] if isinstance(info, dict) and "config" in info else _read_json(folder / CONFIG)
    if not isinstance(config, dict):
        raise SwmctlError(f"{folder}: eval_info.json / eval_config.json holds no evaluation config")
    by_seed: dict[int, dict[str, Any]] = {}
    for p in sorted((folder / EPISODES).glob("seed_*.json")):
        rec = _read_json(p)
        if isinstance(rec, dict) and "seed" in rec:
            by_seed[int(rec["seed"])] = rec
    if info is not None:  # a finished run: its own records win, and only its seeds count
        for rec in info.get("per_episode", []):
            by_seed[int(rec["seed"])] = rec
        wanted = set(int(s) for s in config.get("seeds", by_seed))
        by_seed = {s: r for s, r in by_seed.items() if s in wanted}
    videos = {}
    for s, rec in by_seed.items():
        v = folder / VIDEOS / str(rec.get("video") or f"seed_{s}.mp4")
        if v.is_file():
            videos[s] = v
    return EvalRun(folder, config, [by_seed[s] for s in sorted(by_seed)], videos)


def read_run(folder: Path) -> TrainRun:
    """A training run: world model if its config names a SAQA dataset, else a base policy."""
    config: dict[str, Any] = {}
    if (folder / "config.yaml").is_file():
        from swmctl.utils.io import read_yaml_mapping

        config = read_yaml_mapping(folder / "config.yaml", "run config")
    kind = "swm" if "saqa" in config or (folder / "best" / "swm.json").is_file() else "policy"
    log = []
    lines = (folder / "log.jsonl").read_text().splitlines() if (folder / "log.jsonl").is_file() else []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            log.append(json.loads(line))
        except ValueError:
            # a run killed mid-write leaves a torn last line; earlier ones are whole
            if i < len(lines) - 1:
                raise SwmctlError(f"malformed line {i + 1} in {folder / 'log.jsonl'}") from None
    card_path = next((p for p in (folder / "best" / "README.md", folder / "last" / "README.md") if p.is_file()), None)
    return TrainRun(folder, kind, config, log, card_path.read_text() if card_path else None)


def read_eval_only(path: Path) -> EvalOnly:
    data = _read_json(path)
    if not isinstance(data, dict):
        raise SwmctlError(f"{path} is not the output of 'swmctl train --eval-only --json' (a JSON object)")
    qa = {k: v for k, v in data.items() if isinstance(v, dict) and "per_family" in v}
    ranking = {k: v for k, v in data.items() if isinstance(v, dict) and "auc" in v}
    if not qa and not ranking:
        raise SwmctlError(f"{path} is not the output of 'swmctl train --eval-only --json' (no accuracy reports)")
    return EvalOnly(path, qa, ranking)


def is_eval_folder(p: Path) -> bool:
    return (p / INFO).is_file() or (p / CONFIG).is_file()


def is_train_run(p: Path) -> bool:
    return (p / "log.jsonl").is_file() or ((p / "config.yaml").is_file() and (p / "best").is_dir())


def collect_inputs(paths: Sequence[str | Path]) -> ReportInputs:
    """Sort ``paths`` into eval folders, training runs and eval-only JSON files."""
    if not paths:
        raise SwmctlError("usage: swmctl report DIR [DIR ...] --out report.html (eval folders, training runs, "
                          "--eval-only --json files)")
    inputs = ReportInputs()
    for raw in paths:
        p = Path(raw)
        if not p.exists():
            raise SwmctlError(f"no such file or folder: {p}")
        if p.is_file() and p.name == INFO:
            p = p.parent  # eval_info.json named directly: its folder
        if p.is_file():
            inputs.eval_only.append(read_eval_only(p))
        elif is_eval_folder(p):
            inputs.evals.append(read_eval(p))
        elif is_train_run(p):
            inputs.runs.append(read_run(p))
        else:
            raise SwmctlError(f"{p} is neither an eval folder (eval_info.json) nor a training run (log.jsonl, "
                              "config.yaml + best/)")
    return inputs
