"""The paper's policy-improvement tables in one resumable run: collect, train, evaluate, tabulate.

Rows (``ROWS``) are the paper's tasks: LangTable push, push with the OOD block set, multi-step
push (two push subgoals, switched by the world model's zero-horizon answers, each proposed by its
own push task's base policy), OGBench stacking and stacking with the OOD background. Columns are
``base`` (the base diffusion policy alone), ``idql``, ``avd`` and ``swm`` (the base policy's
proposals refined by planning with the semantic world model); a row lists the columns it has.
A multi-step row's base column executes its push policies' proposals unrefined, switched by the
same world-model answers as its SWM column (the base policies cannot tell a subgoal is done).

The work is a list of cells (``Cell``): collecting a task's expert demonstrations (and, for the
baselines, noisy-expert episodes), training a base policy, an IDQL agent or an AVD model, and
evaluating one (row, column) over the seeds. A finished cell leaves a done-marker
``ROOT/cells/<id>.json`` holding the key it ran with (data, configs, seeds, settings, and the keys
of the cells it depends on) and its summary; a re-run skips every cell whose marker holds the
same key, and a cell whose key changed runs again on top of its own resumable output (collect
skips finished episodes, the trainers resume from ``last/``, an evaluation from its finished
episodes: more seeds add episodes; other settings, a retrained policy or a rewritten world-model
checkpoint evaluate into a new folder ``eval/<row>/<column>_<digest>``). ``ROOT/table.md`` and
``ROOT/table.json`` are rebuilt from the markers after every cell; a cell that fails (one line)
is reported there, the cells that need it as blocked ("base policy missing"), and the run goes
on with the others.

Data: the base policy of a row trains on its task's expert demonstrations, collected in the row's
scene (``ood`` rows in the OOD scene). IDQL trains on the task's expert and noisy-expert
episodes (its rewards are the task's success). One AVD model per world trains on the expert and
noisy-expert episodes of that world's in-distribution baseline tasks (``AVD_TASKS``, whatever
rows are selected), unless a trained AVD run is given. Trained base policies and IDQL agents may
be given too (``policy_runs``, ``idql_runs``: no collect or train cell), and evaluation folders
run elsewhere with a cell's settings and weights are adopted into it (``adopt``, by fingerprint:
``runner.adopt_episodes``), so a table can be written from cells made by plain ``swmctl eval``.

Modules: ``rows`` (the catalogue of rows), ``config`` (``TableConfig``), ``plan`` (the cells and
their keys), ``state`` (done-markers and what a cell waits for), ``table`` (table.json and
table.md), ``run`` (running the cells beside other lanes).
"""

from __future__ import annotations

from swmctl.evaluation.improvement.config import TableConfig, parse_list, planner_settings_for
from swmctl.evaluation.improvement.plan import Cell, Entry, Plan, given_runs, task_slug
from swmctl.evaluation.improvement.rows import (AVD_TASKS, COLUMN_TITLES, COLUMNS, GROUP_TITLES, GROUPS, MULTISTEP, PUSH,
                                                PUSH_OOD, ROWS, STACK, STACK_OOD, STAGES, Row, select_rows)
from swmctl.evaluation.improvement.run import describe, run_part, run_table
from swmctl.evaluation.improvement.state import Markers, cell_state
from swmctl.evaluation.improvement.table import entry_text, table_json, table_markdown, write_table

__all__ = ["AVD_TASKS", "COLUMN_TITLES", "COLUMNS", "GROUP_TITLES", "GROUPS", "MULTISTEP", "PUSH", "PUSH_OOD", "ROWS",
           "STACK", "STACK_OOD", "STAGES", "Cell", "Entry", "Markers", "Plan", "Row", "TableConfig", "cell_state",
           "describe", "entry_text", "given_runs", "parse_list", "planner_settings_for", "run_part", "run_table", "select_rows",
           "table_json", "table_markdown", "task_slug", "write_table"]
