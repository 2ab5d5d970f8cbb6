"""Closed-loop evaluation: episodes in parallel workers, success rates with Wilson intervals."""

from swmctl.evaluation.intervals import wilson_interval
from swmctl.evaluation.runner import EvalConfig, evaluate

__all__ = ["EvalConfig", "evaluate", "wilson_interval"]
