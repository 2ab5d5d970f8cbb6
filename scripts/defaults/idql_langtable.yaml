# IDQL on a LangTable push task in the policy-improvement table (docs/baselines.md): the behaviour
# policy gets the base policy's recipe (scripts/defaults/policy_langtable.yaml: the auxiliary block
# target) with IDQL's 8-action horizon; the critics are IQL's defaults (swmctl/policies/idql_train.py).
# 4,000 steps fit five tasks into one session on 2 cores (about 20 minutes each on one thread); the
# critics of the first real run had converged by 3,200 (docs/baselines.md).
threads: 1
max_steps: 4000
max_minutes: 60
aux_state_keys: [block_xy]
aux_weight: 1.0
