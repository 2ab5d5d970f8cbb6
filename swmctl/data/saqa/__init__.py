"""SAQA (state-action-question-answer) datasets: question families, templates, generation, reading.

Public API:

- :func:`question_text` / :func:`answer_question`: family + slots -> canonical question text, and
  its answer from privileged state (shared with the planner).
- :func:`make_saqa` (``swmctl make-saqa``): collections -> ``saqa.parquet`` + ``meta.json`` + ``stats.json``.
- :class:`SaqaDataset`: the trainer's reader (rows, ``get_example``, ``sampling_weights``).
"""

from swmctl.data.saqa.dataset import SaqaDataset, SaqaRow
from swmctl.data.saqa.generate import SaqaOptions, SaqaReport, make_saqa
from swmctl.data.saqa.questions import FAMILIES, answer_question, families_of, question_text
from swmctl.data.saqa.splits import SplitRule, make_rule
from swmctl.data.saqa.stats import balance_weights

__all__ = ["FAMILIES", "SaqaDataset", "SaqaOptions", "SaqaReport", "SaqaRow", "SplitRule", "answer_question",
           "balance_weights", "families_of", "make_rule", "make_saqa", "question_text"]
