"""Paired comparison of two evaluations: the exact McNemar test and `swmctl compare`."""

import json
import subprocess
import sys

import pytest

from swmctl.errors import SwmctlError
from swmctl.evaluation.paired import compare_evals, mcnemar_exact


def test_exact_mcnemar_on_known_numbers():
    # two-sided binomial tail at 1/2: 2 * sum_{i<=5} C(20, i) / 2**20
    assert mcnemar_exact(5, 15) == pytest.approx(0.041389, abs=1e-6)
    assert mcnemar_exact(15, 5) == mcnemar_exact(5, 15)
    assert mcnemar_exact(7, 1) == pytest.approx(0.070313, abs=1e-6)
    assert mcnemar_exact(2, 2) == 1.0 and mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(0, 10) == pytest.approx(2 / 1024)
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 3)


def write_eval(folder, outcomes):
    (folder / "episodes").mkdir(parents=True)
    for seed, success in outcomes.items():
        rec = {"seed": seed, "success": success, "steps": 10, "plans": 3, "plan_s": 0.1, "wall_s": 1.0}
        (folder / "episodes" / f"seed_{seed}.json").write_text(json.dumps(rec))
    return folder


def test_compare_pairs_the_shared_seeds_and_the_cli_prints_it(tmp_path):
    a = write_eval(tmp_path / "a", {1: True, 2: True, 3: False, 4: False, 5: True})
    b = write_eval(tmp_path / "b", {1: True, 2: False, 3: True, 4: False, 6: True})
    r = compare_evals(a, b)
    assert r.seeds == (1, 2, 3, 4) and (r.successes_a, r.successes_b) == (2, 2)
    assert r.only_a == (2,) and r.only_b == (3,) and r.p_value == 1.0
    assert (r.unpaired_a, r.unpaired_b) == (1, 1)
    out = subprocess.run([sys.executable, "-m", "swmctl", "compare", str(a), str(b), "--json"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["only_b"] == [3]


def test_compare_errors_are_one_line(tmp_path):
    with pytest.raises(SwmctlError, match="not an evaluation folder"):
        compare_evals(tmp_path / "nowhere", tmp_path)
    a = write_eval(tmp_path / "a", {1: True})
    b = write_eval(tmp_path / "b", {2: True})
    with pytest.raises(SwmctlError, match="share no seed"):
        compare_evals(a, b)
    (tmp_path / "e" / "episodes").mkdir(parents=True)
    with pytest.raises(SwmctlError, match="no finished episodes"):
        compare_evals(tmp_path / "e", a)
    out = subprocess.run([sys.executable, "-m", "swmctl", "compare", str(tmp_path / "nowhere"), str(a)],
                         capture_output=True, text=True)
    assert out.returncode == 2 and len(out.stdout.strip().splitlines() + out.stderr.strip().splitlines()) == 1
