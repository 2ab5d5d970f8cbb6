"""Reader for SAQA datasets: what the world-model trainer iterates over.

>>> ds = SaqaDataset("saqa_dir", split="train")
>>> image, actions, question, answer = ds.get_example(0)   # (H, W, 3) uint8, (h, A) float32, str, bool
>>> w = ds.sampling_weights()                               # family x answer balancing, mean 1

Columns are read memory-mapped; frames and actions are read on demand from the source
collections. HDF5 handles are cached per process (and reopened after a fork, since h5py handles
must not cross a fork), so DataLoader workers each keep their own.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from swmctl.data.manifest import read_json
from swmctl.data.saqa.checks import check_meta
from swmctl.data.saqa.generate import FORMAT_NAME, META, PARQUET, STATS
from swmctl.data.saqa.splits import SPLITS
from swmctl.data.saqa.stats import Counts, balance_weights
from swmctl.data.store import TrajectoryStore
from swmctl.errors import SwmctlError

SPLIT_ALIASES = {"ood": ("ood_test",), "all": SPLITS}
_COLUMNS = ("collection", "seed", "start", "horizon", "family", "template", "question", "answer", "split", "ood")
_BRANCH_COLUMNS = ("branch", "branch_kind", "group")  # format version 2
_OPTIONAL_COLUMNS = ("negated",)  # read where present (the graded ranking loss needs the polarity)


@dataclass(frozen=True)
class SaqaRow:
    question: str
    answer: bool
    family: str
    horizon: int
    seed: int
    start: int
    collection: str  # the source collection folder
    template: int
    split: str
    ood: bool
    branch: int = -1  # -1: a trunk row; else the episode's branch whose actions and outcome it asks about
    branch_kind: str = ""
    group: int = -1  # rows of one group share start, horizon and question (within one episode)


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    root = Path(path)
    if not root.is_dir():
        raise SwmctlError(f"no such SAQA dataset folder: {root}")
    mpath = root / META
    if not mpath.is_file():
        raise SwmctlError(f"{root} is not a SAQA dataset (no {META}); run 'swmctl make-saqa' first")
    return check_meta(read_json(mpath, "SAQA description"), mpath, FORMAT_NAME)


def read_counts(path: str | os.PathLike) -> Counts:
    p = Path(path) / STATS
    try:
        return Counts.from_json(json.loads(p.read_text()))
    except (OSError, json.JSONDecodeError, KeyError) as e:
        raise SwmctlError(f"cannot read {p}: {e}") from None


class SaqaDataset:
    """Rows of one split (``train`` | ``test`` | ``ood`` (= ood_test) | ``ood_train`` | ``all``)."""

    def __init__(self, path: str | os.PathLike, split: str = "train"):
        self.root = Path(path)
        self.meta = read_meta(self.root)
        want = SPLIT_ALIASES.get(split, (split,))
        if any(s not in SPLITS for s in want):
            raise SwmctlError(f"unknown split {split!r}: choose train, test, ood, ood_train, ood_test or all")
        self.split = split
        ppath = self.root / self.meta.get("parquet", PARQUET)
        try:
            n_rows = pq.ParquetFile(ppath, memory_map=True).metadata.num_rows
            if n_rows != self.meta.get("rows"):
                raise SwmctlError(f"{ppath} has {n_rows} rows but {META} says {self.meta.get('rows')}; "
                                  "the dataset is incomplete, regenerate it")
            # Filter while reading (row group by row group) so the other splits never sit in memory.
            flt = None if set(want) == set(SPLITS) else pc.is_in(pc.field("split"), value_set=pa.array(list(want)))
            names = set(pq.ParquetFile(ppath, memory_map=True).schema_arrow.names)
            cols = list(_COLUMNS) + [c for c in (*_BRANCH_COLUMNS, *_OPTIONAL_COLUMNS) if c in names]
            table = pq.read_table(ppath, columns=cols, memory_map=True, filters=flt,
                                  read_dictionary=["family", "question", "split", "branch_kind"])
        except (OSError, pa.ArrowException) as e:
            raise SwmctlError(f"cannot read {ppath}: {e}") from None
        self.table = table.combine_chunks()
        self._cols = {k: self.table[k].to_numpy() for k in ("collection", "seed", "start", "horizon", "template")}
        n = self.table.num_rows
        has_branches = "branch" in self.table.column_names
        self._cols["branch"] = self.table["branch"].to_numpy() if has_branches else np.full(n, -1, np.int32)
        self._cols["group"] = self.table["group"].to_numpy() if has_branches else np.full(n, -1, np.int32)
        if has_branches and n:
            kinds = self.table["branch_kind"].combine_chunks()
            self._kind_names = [str(x) for x in kinds.dictionary.to_pylist()]
            self._kind_codes = kinds.indices.to_numpy(zero_copy_only=False)
        else:
            self._kind_names, self._kind_codes = [""], np.zeros(n, np.int32)
        self._answer = self.table["answer"].to_numpy(zero_copy_only=False)
        self._negated = (self.table["negated"].to_numpy(zero_copy_only=False).astype(bool)
                         if "negated" in self.table.column_names else np.zeros(n, bool))
        fam = self.table["family"].combine_chunks() if self.table.num_rows else None
        # Family as small integer codes into a list of names (cheap per-row access and weighting).
        if fam is not None and isinstance(fam, pa.DictionaryArray):
            self._fam_names = [str(x) for x in fam.dictionary.to_pylist()]
            self._fam_codes = fam.indices.to_numpy(zero_copy_only=False)
        else:
            names = np.asarray(self.table["family"].to_pylist(), dtype=object)
            u, codes = np.unique(names, return_inverse=True) if len(names) else (np.array([]), np.array([], int))
            self._fam_names, self._fam_codes = [str(x) for x in u], codes
        self._paths = [c["path"] for c in self.meta["collections"]]
        self._stores: dict[int, TrajectoryStore] = {}
        self._pid = os.getpid()

    def __len__(self) -> int:
        return self.table.num_rows

    # --- columns ---------------------------------------------------------------------------------

    @property
    def answers(self) -> np.ndarray:
        return self._answer

    @property
    def horizons(self) -> np.ndarray:
        return self._cols["horizon"]

    @property
    def seeds(self) -> np.ndarray:
        return self._cols["seed"]

    @property
    def starts(self) -> np.ndarray:
        return self._cols["start"]

    @property
    def negated(self) -> np.ndarray:
        """Per-row polarity of the question's template (True: the answer is NOT the predicate)."""
        return self._negated

    @property
    def branch_ids(self) -> np.ndarray:
        """Per-row branch index within its episode (-1 for trunk rows)."""
        return self._cols["branch"]

    @property
    def groups(self) -> np.ndarray:
        """Per-row question group within its episode (-1 for trunk rows)."""
        return self._cols["group"]

    def branch_kinds(self) -> np.ndarray:
        """Per-row branch kind ("" for trunk rows)."""
        return np.asarray(self._kind_names, dtype=object)[self._kind_codes]

    @property
    def collections(self) -> np.ndarray:
        """Per-row index into the source collections (``meta['collections']``)."""
        return self._cols["collection"]

    @property
    def family_codes(self) -> np.ndarray:
        """Per-row family as an index into :attr:`family_names`."""
        return self._fam_codes

    @property
    def family_names(self) -> list[str]:
        return self._fam_names

    def families(self) -> np.ndarray:
        """Per-row family names."""
        return np.asarray(self._fam_names, dtype=object)[self._fam_codes]

    def sampling_weights(self) -> np.ndarray:
        """Weights (mean 1) that balance family x answer within this split."""
        return balance_weights(self._fam_codes, self._answer)

    def _check(self, i: int) -> int:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"row {i} out of range for {n} rows")
        return i % n

    def __getitem__(self, i: int) -> SaqaRow:
        i = self._check(int(i))
        c = self._cols
        return SaqaRow(question=str(self.table["question"][i].as_py()), answer=bool(self._answer[i]),
                       family=self._fam_names[self._fam_codes[i]], horizon=int(c["horizon"][i]),
                       seed=int(c["seed"][i]), start=int(c["start"][i]),
                       collection=self._paths[int(c["collection"][i])], template=int(c["template"][i]),
                       split=str(self.table["split"][i].as_py()), ood=bool(self.table["ood"][i].as_py()),
                       branch=int(c["branch"][i]), branch_kind=self._kind_names[self._kind_codes[i]],
                       group=int(c["group"][i]))

    # --- frames and actions ------------------------------------------------------------------------

    def store(self, collection: int) -> TrajectoryStore:
        """The (per-process cached) store of a source collection."""
        if os.getpid() != self._pid:  # forked worker: the parent's h5py handles are unusable here
            self._stores = {}
            self._pid = os.getpid()
        st = self._stores.get(collection)
        if st is None:
            st = self._stores[collection] = TrajectoryStore(self._paths[collection])
        return st

    def get_example(self, i: int) -> tuple[np.ndarray, np.ndarray, str, bool]:
        """(start image uint8 HxWx3, actions (h, A) float32, question, answer) of row ``i``."""
        i = self._check(int(i))
        c = self._cols
        st = self.store(int(c["collection"][i]))
        seed, start, h = int(c["seed"][i]), int(c["start"][i]), int(c["horizon"][i])
        g = st.group(seed)
        image = np.asarray(g["obs/rgb"][start], dtype=np.uint8)
        b = int(c["branch"][i])
        if b >= 0:  # a branch row: the trunk's frame, the branch's actions
            actions = np.asarray(g["branches/actions"][b, :h], dtype=np.float32)
        else:
            actions = np.asarray(g["actions"][start:start + h], dtype=np.float32)
        return image, actions, str(self.table["question"][i].as_py()), bool(self._answer[i])

    def end_image(self, i: int) -> np.ndarray:
        """The frame the question is about (S_{start + horizon}); for inspection, not training."""
        i = self._check(int(i))
        c = self._cols
        if int(c["branch"][i]) >= 0:
            raise SwmctlError(f"row {i} is about a counterfactual branch, which has no rendered frames")
        st = self.store(int(c["collection"][i]))
        return st.frames(int(c["seed"][i]), int(c["start"][i]) + int(c["horizon"][i]))

    def close(self) -> None:
        for st in self._stores.values():
            st.close()
        self._stores = {}

    def __getstate__(self) -> dict[str, Any]:
        # Pickled into DataLoader workers (spawn): drop open HDF5 handles, they are reopened lazily.
        d = dict(self.__dict__)
        d["_stores"] = {}
        return d
