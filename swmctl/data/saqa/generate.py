"""``swmctl make-saqa``: turn collections into a state-action-question-answer Parquet dataset.

For every state ``i`` of every episode, up to ``horizons`` distinct horizons are drawn from
``[0, min(max_horizon, T - i)]``; for each (i, h) every family asks ``per_family`` questions
(relative families only when h > 0), each with a random paraphrase. Predicates are evaluated
with numpy over all (i, h) pairs and slot combinations of an episode at once.

Rows reference frames and actions by (collection, seed, start, horizon); images are never
copied. The Parquet file is streamed in row groups with ParquetWriter and renamed into place
when complete; ``meta.json`` (sources, options, counts) and ``stats.json`` are written after it.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from swmctl.data.saqa.family import Family
from swmctl.data.saqa.questions import FAMILIES, WORLDS, families_of
from swmctl.data.saqa.splits import SPLITS, SplitRule
from swmctl.data.saqa.stats import Counts
from swmctl.data.saqa.templates import Template, get_templates
from swmctl.data.store import TrajectoryStore
from swmctl.data.saqa.checks import check_collections, check_finite_states
from swmctl.errors import SwmctlError
from swmctl.utils.outdirs import check_out_folder
from swmctl.utils.io import atomic_path, write_json_atomic

FORMAT_NAME = "swmctl-saqa"
FORMAT_VERSION = 2  # 2: branch rows (columns branch, branch_kind, group); version 1 files read as trunk-only
PARQUET = "saqa.parquet"
META = "meta.json"
STATS = "stats.json"
FAMILY_NAMES = tuple(FAMILIES)  # fixed family ids (index into this tuple)

SCHEMA = pa.schema([
    ("collection", pa.int16()),  # index into meta.json "collections"
    ("seed", pa.int32()),  # episode seed
    ("start", pa.int32()),  # i: the frame before the actions
    ("horizon", pa.int16()),  # h: actions a[i:i+h]; the question is about S_{i+h}
    ("family", pa.string()),
    ("template", pa.int16()),  # paraphrase index within the family
    ("question", pa.string()),
    ("answer", pa.bool_()),
    ("negated", pa.bool_()),  # the template's polarity is negative (answer = not predicate)
    ("obj_a", pa.int8()),  # slot indices (-1 = unused): objects in the episode's name order
    ("obj_b", pa.int8()),
    ("slot_x", pa.int8()),  # direction / region index in the family's vocabulary
    ("split", pa.string()),  # train | test | ood_train | ood_test
    ("ood", pa.bool_()),
    # Branch rows: the start frame is the trunk's frame ``start``, the actions are branch
    # ``branch``'s first ``horizon`` actions and the answer is about that branch's state. Rows of
    # one ``group`` (unique within an episode) share start, horizon and question and differ
    # only in the branch: the within-start ranking data. Trunk rows have -1 / "" / -1.
    ("branch", pa.int32()),
    ("branch_kind", pa.string()),
    ("group", pa.int32()),
])


@dataclass
class SaqaOptions:
    horizons: int = 4
    max_horizon: int = 20
    seed: int = 0
    per_family: int = 2  # questions per family per (state, horizon)
    balance: bool = False  # pick slot combinations so each family's answers are ~50% yes
    chunk_rows: int = 262_144  # rows per Parquet row group (and the most held in memory)
    branches: bool = True  # emit rows for the collections' counterfactual branches
    branch_horizons: int = 3  # horizons per branch point: the full chunk, its half, one at random
    mixed_only_prob: float = 0.3  # a family with no question whose answer differs across the
    # branches still asks one (all-same answers teach that these actions change nothing) this often

    def check(self) -> None:
        if self.horizons < 1:
            raise SwmctlError(f"--horizons must be >= 1, got {self.horizons}")
        if self.max_horizon < 0:
            raise SwmctlError(f"--max-horizon must be >= 0, got {self.max_horizon}")
        if self.per_family < 1:
            raise SwmctlError(f"--per-family must be >= 1, got {self.per_family}")
        if self.chunk_rows < 1:
            raise SwmctlError(f"chunk_rows must be >= 1, got {self.chunk_rows}")
        if self.branch_horizons < 1:
            raise SwmctlError(f"--branch-horizons must be >= 1, got {self.branch_horizons}")


@dataclass
class SaqaReport:
    out: Path
    rows: int = 0
    branch_rows: int = 0  # of which from counterfactual branches
    episodes: int = 0
    wall_s: float = 0.0
    bytes: int = 0
    rows_by_split: dict[str, int] = field(default_factory=dict)
    counts: Counts | None = None

    @property
    def rows_per_s(self) -> float:
        return self.rows / self.wall_s if self.wall_s > 0 else 0.0


# --- per-episode generation ----------------------------------------------------------------------


def sample_pairs(num_steps: int, opts: SaqaOptions, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(start, horizon) pairs: per state, ``horizons`` distinct h in [0, min(max_h, T - i)]."""
    n = num_steps + 1
    hs = np.arange(opts.max_horizon + 1)
    limit = np.minimum(opts.max_horizon, num_steps - np.arange(n))
    keys = rng.random((n, opts.max_horizon + 1))
    keys[hs[None, :] > limit[:, None]] = np.inf
    k = min(opts.horizons, opts.max_horizon + 1)
    pick = np.sort(np.argsort(keys, axis=1, kind="stable")[:, :k], axis=1)
    ok = np.take_along_axis(keys, pick, axis=1) < np.inf
    starts = np.broadcast_to(np.arange(n)[:, None], pick.shape)[ok]
    return starts.astype(np.int64), pick[ok].astype(np.int64)


class _TextCache:
    """Question strings of one family for every (template, combination), per object-name list."""

    def __init__(self) -> None:
        self._cache: dict[tuple[str, tuple[str, ...]], np.ndarray] = {}

    def get(self, fam: Family, tpls: Sequence[Template], names: tuple[str, ...]) -> np.ndarray:
        key = (fam.name, names)
        arr = self._cache.get(key)
        if arr is None:
            c = fam.combos(len(names))
            obj_text = [WORLDS[fam.world].object_text(n) for n in names]
            osl, vs = fam.object_slots(), fam.vocab_slot()
            arr = np.empty((len(tpls), len(c)), dtype=object)
            for k in range(len(c)):
                st: dict[str, str] = {}
                if len(osl) > 0:
                    st[osl[0]] = obj_text[c.a[k]]
                if len(osl) > 1:
                    st[osl[1]] = obj_text[c.b[k]]
                if vs:
                    st[vs] = fam.vocab_text[c.x[k]]
                for t, tpl in enumerate(tpls):
                    arr[t, k] = tpl.render(st)
            self._cache[key] = arr
        return arr


def episode_rows(states: dict[str, np.ndarray], num_steps: int, names: tuple[str, ...], world: str,
                 opts: SaqaOptions, rng: np.random.Generator, templates: dict[str, tuple[Template, ...]],
                 texts: _TextCache) -> dict[str, np.ndarray]:
    """All question rows of one episode as column arrays (no collection/seed/split columns)."""
    starts, hors = sample_pairs(num_steps, opts, rng)
    cols: dict[str, list[np.ndarray]] = {k: [] for k in
                                         ("start", "horizon", "family", "template", "question", "answer",
                                          "negated", "obj_a", "obj_b", "slot_x")}
    for fam in families_of(world):
        rows = np.flatnonzero(hors > 0) if fam.relative else np.arange(len(starts))
        if len(rows) == 0:
            continue
        i, h = starts[rows], hors[rows]
        combos = fam.combos(len(names))
        pred, valid = fam.fn(states, i, i + h, combos)
        tpls = templates[fam.name]
        neg_of = np.array([t.negated for t in tpls])
        n, k = pred.shape
        ar = np.arange(n)
        tpl = rng.integers(len(tpls), size=(n, opts.per_family))
        chosen = np.zeros((n, k), dtype=bool)
        table = texts.get(fam, tpls, names)
        for p in range(opts.per_family):
            key = rng.random((n, k))
            neg = neg_of[tpl[:, p]]
            usable = valid & ~chosen
            if opts.balance:
                # Each row prefers combinations with a target answer and falls back to the other
                # answer only when none has it. P(target = yes) = q is solved per episode so that
                # the expected yes-rate is 1/2 given how often each answer is available at all
                # (P(yes) = q * Y + (1 - q) * (1 - N)); q = 1 when yes is too rare to reach 1/2.
                ans = pred ^ neg[:, None]
                y = (ans & usable).any(1).mean()
                no = (~ans & usable).any(1).mean()
                denom = y - (1.0 - no)
                q = float(np.clip((0.5 - (1.0 - no)) / denom, 0.0, 1.0)) if denom > 1e-9 else 0.5
                target = rng.random(n) < q
                key += (ans != target[:, None]) * 2.0
            key[~usable] = np.inf
            c = np.argmin(key, axis=1)
            ok = key[ar, c] < np.inf
            if not ok.any():
                continue
            r, c = ar[ok], c[ok]
            chosen[r, c] = True
            cols["start"].append(i[r])
            cols["horizon"].append(h[r])
            cols["family"].append(np.full(len(r), FAMILY_NAMES.index(fam.name), dtype=np.int16))
            cols["template"].append(tpl[r, p])
            cols["question"].append(table[tpl[r, p], c])
            cols["answer"].append(pred[r, c] ^ neg[r])
            cols["negated"].append(neg[r])
            cols["obj_a"].append(combos.a[c])
            cols["obj_b"].append(combos.b[c])
            cols["slot_x"].append(combos.x[c])
    out = {k: (np.concatenate(v) if v else np.zeros(0)) for k, v in cols.items()}
    # Row order: by start, then horizon, then family order (stable): easy to read and to diff.
    order = np.lexsort((out["horizon"], out["start"])) if len(out["start"]) else np.zeros(0, dtype=np.int64)
    return {k: v[order] for k, v in out.items()}


def branch_horizon_set(h_max: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """Horizons asked at one branch point: the full chunk, its half, then random distinct ones."""
    hs = [h_max] + ([h_max // 2] if h_max >= 2 else [])
    rest = [h for h in range(1, h_max + 1) if h not in hs]
    rng.shuffle(rest)
    return np.array(sorted(set((hs + rest)[:k])), dtype=np.int64)


def branch_rows(branches: Any, names: tuple[str, ...], world: str, opts: SaqaOptions, rng: np.random.Generator,
                templates: dict[str, tuple[Template, ...]], texts: _TextCache) -> dict[str, np.ndarray]:
    """Question rows of an episode's branches, grouped: for each branch point, horizon and family,
    questions whose slot combination is valid on every branch of the point (preferring those
    whose answer differs between branches), each asked of every branch with one paraphrase."""
    cols: dict[str, list[np.ndarray]] = {k: [] for k in
                                         ("start", "horizon", "family", "template", "question", "answer",
                                          "negated", "obj_a", "obj_b", "slot_x", "branch", "branch_kind", "group")}
    h_max = branches.horizon
    kind_names = np.array(branches.kinds, dtype=object)
    group = 0
    for start in np.unique(branches.start):
        members = np.flatnonzero(branches.start == start)
        k = len(members)
        # the branch states laid end to end on one time axis: branch m occupies m*(H+1) .. m*(H+1)+H
        states = {key: v[members].reshape(k * (h_max + 1), *v.shape[2:]) for key, v in branches.states.items()}
        base = np.arange(k) * (h_max + 1)
        for h in branch_horizon_set(h_max, opts.branch_horizons, rng):
            for fam in families_of(world):
                combos = fam.combos(len(names))
                pred, valid = fam.fn(states, base, base + h, combos)  # (k, C)
                usable = valid.all(0)
                if not usable.any():
                    continue
                mixed = usable & pred.any(0) & ~pred.all(0)
                n_pick = opts.per_family if mixed.any() else int(rng.random() < opts.mixed_only_prob)
                if n_pick == 0:
                    continue
                key = rng.random(len(combos)) + np.where(mixed, 0.0, 2.0)
                key[~usable] = np.inf
                picks = np.argsort(key)[:n_pick]
                picks = picks[key[picks] < np.inf]
                tpls = templates[fam.name]
                table = texts.get(fam, tpls, names)
                for c in picks:
                    t = int(rng.integers(len(tpls)))
                    neg = bool(tpls[t].negated)
                    cols["start"].append(np.full(k, start))
                    cols["horizon"].append(np.full(k, h))
                    cols["family"].append(np.full(k, FAMILY_NAMES.index(fam.name), dtype=np.int16))
                    cols["template"].append(np.full(k, t))
                    cols["question"].append(np.full(k, table[t, c], dtype=object))
                    cols["answer"].append(pred[:, c] ^ neg)
                    cols["negated"].append(np.full(k, neg))
                    cols["obj_a"].append(np.full(k, combos.a[c]))
                    cols["obj_b"].append(np.full(k, combos.b[c]))
                    cols["slot_x"].append(np.full(k, combos.x[c]))
                    cols["branch"].append(members)
                    cols["branch_kind"].append(kind_names[branches.kind[members]])
                    cols["group"].append(np.full(k, group))
                    group += 1
    return {k: (np.concatenate(v) if v else np.zeros(0)) for k, v in cols.items()}


def _trunk_extras(n: int) -> dict[str, np.ndarray]:
    return {"branch": np.full(n, -1, np.int64), "branch_kind": np.full(n, "", dtype=object),
            "group": np.full(n, -1, np.int64)}


# --- collections ---------------------------------------------------------------------------------


def _open_collection(path: Path) -> tuple[TrajectoryStore, str, bool]:
    store = TrajectoryStore(path)
    world = store.config.get("env") or store.manifest.get("env")
    if world not in WORLDS:
        raise SwmctlError(f"{path}: collection env {world!r} has no question families "
                          f"(known: {', '.join(WORLDS)})")
    if len(store) == 0:
        raise SwmctlError(f"{path}: the collection holds no episodes")
    return store, world, bool(store.config.get("ood", False))


def _read_branches(store: TrajectoryStore, seed: int, world: str) -> Any:
    """The episode's branches (None without), checked against the world's state keys."""
    where = f"{store.root} seed {seed}"
    try:
        br = store.branches(seed)
    except (OSError, KeyError, ValueError, RuntimeError) as e:
        raise SwmctlError(f"{where}: cannot read the branches ({type(e).__name__}: {e})") from None
    if br is None:
        return None
    missing = [k for k in WORLDS[world].state_keys if k not in br.states]
    if missing:
        raise SwmctlError(f"{where}: branches lack states {', '.join(missing)}")
    for k in WORLDS[world].state_keys:
        if not np.all(np.isfinite(br.states[k])):
            raise SwmctlError(f"{where}: branch state {k!r} holds NaN or inf")
    return br


def _read_episode(store: TrajectoryStore, seed: int, world: str) -> tuple[dict[str, np.ndarray], int, tuple[str, ...]]:
    """States, T and object names of one episode, with clear errors for broken files."""
    info = WORLDS[world]
    where = f"{store.root} seed {seed}"
    try:
        g = store.group(seed)
        meta = json.loads(g.attrs["meta_json"])
        num_steps = int(g["actions"].shape[0])
        sg = g["states"]
        missing = [k for k in info.state_keys if k not in sg]
        if missing:
            raise SwmctlError(f"{where}: episode lacks states {', '.join(missing)} (a {world} episode has "
                              f"{', '.join(info.state_keys)})")
        states = {k: sg[k][()] for k in info.state_keys}
    except SwmctlError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError) as e:
        raise SwmctlError(f"{where}: cannot read the episode ({type(e).__name__}: {e})") from None
    names = meta.get(info.names_attr)
    if isinstance(names, str):
        names = json.loads(names)
    if not names:
        raise SwmctlError(f"{where}: episode has no {info.names_attr!r} attribute")
    for k, v in states.items():
        if len(v) != num_steps + 1:
            raise SwmctlError(f"{where}: state {k!r} has {len(v)} entries for {num_steps} actions (need T + 1)")
        if v.ndim >= 2 and k not in ("peg_xy", "gripper_pos") and v.shape[1] != len(names):
            raise SwmctlError(f"{where}: state {k!r} has {v.shape[1]} objects but {len(names)} names")
    check_finite_states(states, where)
    return states, num_steps, tuple(str(n) for n in names)


def _table(chunks: list[dict[str, np.ndarray]]) -> pa.Table:
    cols = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
    fam_names = np.array(FAMILY_NAMES, dtype=object)
    split_names = np.array(SPLITS, dtype=object)
    arrays = {
        "collection": pa.array(cols["collection"].astype(np.int16)),
        "seed": pa.array(cols["seed"].astype(np.int32)),
        "start": pa.array(cols["start"].astype(np.int32)),
        "horizon": pa.array(cols["horizon"].astype(np.int16)),
        "family": pa.array(fam_names[cols["family"].astype(np.int64)], type=pa.string()),
        "template": pa.array(cols["template"].astype(np.int16)),
        "question": pa.array(cols["question"], type=pa.string()),
        "answer": pa.array(cols["answer"].astype(bool)),
        "negated": pa.array(cols["negated"].astype(bool)),
        "obj_a": pa.array(cols["obj_a"].astype(np.int8)),
        "obj_b": pa.array(cols["obj_b"].astype(np.int8)),
        "slot_x": pa.array(cols["slot_x"].astype(np.int8)),
        "split": pa.array(split_names[cols["split"].astype(np.int64)], type=pa.string()),
        "ood": pa.array(cols["ood"].astype(bool)),
        "branch": pa.array(cols["branch"].astype(np.int32)),
        "branch_kind": pa.array(cols["branch_kind"], type=pa.string()),
        "group": pa.array(cols["group"].astype(np.int32)),
    }
    return pa.table(arrays, schema=SCHEMA)


def make_saqa(data_dirs: Sequence[str | Path], out: str | Path, opts: SaqaOptions, rule: SplitRule,
              templates_dir: Path | None = None,
              on_episode: Callable[[int, int], None] | None = None,
              on_start: Callable[[int], None] | None = None) -> SaqaReport:
    """Generate the dataset into folder ``out``; returns counts and timings.

    ``on_start(total_episodes)`` and ``on_episode(rows_so_far, episodes_so_far)`` drive a progress bar.
    """
    opts.check()
    if not data_dirs:
        raise SwmctlError("give at least one collection folder (DATA_DIR)")
    paths = [Path(d) for d in data_dirs]
    resolved = [p.resolve() for p in paths]
    if len(set(resolved)) != len(resolved):
        raise SwmctlError("the same collection folder is given twice")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SwmctlError(f"--out {out} exists and is not a folder")
    if out.resolve() in resolved:
        raise SwmctlError("--out must not be a collection folder")
    check_out_folder(out, "SAQA dataset")
    templates = get_templates(templates_dir)
    collections = [_open_collection(p) for p in paths]
    check_collections(collections, rule)  # --test-seeds must name some episode
    total_eps = sum(len(s) for s, _, _ in collections)
    if on_start is not None:
        on_start(total_eps)

    t0 = time.perf_counter()
    report = SaqaReport(out=out)
    counts = Counts(FAMILY_NAMES)
    texts = _TextCache()
    out.mkdir(parents=True, exist_ok=True)
    buf: list[dict[str, np.ndarray]] = []
    buf_rows = 0
    sources: list[dict[str, Any]] = []
    with atomic_path(out / PARQUET) as tmp:
        writer = pq.ParquetWriter(tmp, SCHEMA, compression="zstd")
        try:
            for ci, (store, world, ood) in enumerate(collections):
                seeds = store.seeds
                test = rule.is_test(seeds)
                for seed, is_test in zip(seeds, test):
                    states, num_steps, names = _read_episode(store, seed, world)
                    rng = np.random.default_rng([opts.seed, ci, seed])
                    rows = episode_rows(states, num_steps, names, world, opts, rng, templates, texts)
                    rows.update(_trunk_extras(len(rows["start"])))
                    br = _read_branches(store, seed, world) if opts.branches else None
                    if br is not None and len(br):
                        extra = branch_rows(br, names, world, opts, np.random.default_rng([opts.seed, ci, seed, 7]),
                                            templates, texts)
                        if len(extra["start"]):
                            rows = {k: np.concatenate([rows[k], extra[k]]) for k in rows}
                            report.branch_rows += len(extra["start"])
                    n = len(rows["start"])
                    split = int(is_test) + 2 * int(ood)
                    rows["collection"] = np.full(n, ci, dtype=np.int16)
                    rows["seed"] = np.full(n, seed, dtype=np.int64)
                    rows["split"] = np.full(n, split, dtype=np.int8)
                    rows["ood"] = np.full(n, ood, dtype=bool)
                    counts.add(rows["family"].astype(np.int64), rows["answer"].astype(bool),
                               rows["horizon"], rows["split"].astype(np.int64))
                    buf.append(rows)
                    buf_rows += n
                    report.rows += n
                    report.episodes += 1
                    if buf_rows >= opts.chunk_rows:
                        writer.write_table(_table(buf), row_group_size=opts.chunk_rows)
                        buf, buf_rows = [], 0
                    if on_episode is not None:
                        on_episode(report.rows, report.episodes)
                sources.append({"index": ci, "path": str(store.root.resolve()), "env": world, "ood": ood,
                                "episodes": len(store), "config": store.config})
                store.close()
            if buf_rows:
                writer.write_table(_table(buf), row_group_size=opts.chunk_rows)
            if report.rows == 0:
                raise SwmctlError("no questions were generated (episodes too short?)")
        finally:
            writer.close()
    report.wall_s = time.perf_counter() - t0
    report.bytes = (out / PARQUET).stat().st_size
    report.counts = counts
    by_split = counts.data.sum(axis=(0, 1, 2))
    report.rows_by_split = {s: int(by_split[k]) for k, s in enumerate(SPLITS)}
    fam_meta = {f.name: {"world": f.world, "relative": f.relative, "slots": list(f.slots),
                         "vocab": list(f.vocab), "description": f.description,
                         "templates": [{"text": t.text, "polarity": "negative" if t.negated else "positive"}
                                       for t in templates[f.name]]}
                for f in FAMILIES.values()}
    meta = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "parquet": PARQUET,
            "collections": sources,
            "options": {"horizons": opts.horizons, "max_horizon": opts.max_horizon, "seed": opts.seed,
                        "per_family": opts.per_family, "balance": opts.balance, "chunk_rows": opts.chunk_rows,
                        "branches": opts.branches, "branch_horizons": opts.branch_horizons,
                        "mixed_only_prob": opts.mixed_only_prob},
            "branch_rows": report.branch_rows,
            "split": rule.describe(),
            "rows": report.rows, "episodes": report.episodes, "rows_by_split": report.rows_by_split,
            "families": fam_meta, "generation_s": round(report.wall_s, 3), "parquet_bytes": report.bytes}
    write_json_atomic(out / STATS, counts.to_json())
    write_json_atomic(out / META, meta)
    return report
