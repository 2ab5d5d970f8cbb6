# IDQL on an OGBench stacking task in the policy-improvement table (docs/baselines.md): the
# behaviour policy gets the stacking base's recipe (the cubes' positions as an auxiliary target,
# training only) with IDQL's 8-action horizon; the critics are IQL's defaults
# (swmctl/policies/idql_train.py). 4,000 steps, as the LangTable push rows, so that a row
# (noisy collection + IDQL + evaluation) fits about an hour of one core.
threads: 1
max_steps: 4000
max_minutes: 60
aux_state_keys: [cube_pos]
aux_weight: 1.0
