# Zero-horizon contact calibration for the multi-step completion test (docs/world-model.md, "Zero-
# horizon answers at contact"): the fifth-stage model fine-tuned 1,500 steps on a SAQA whose plain
# rows are all zero-horizon (make-saqa --max-horizon 0 --horizons 1 --balance over the five push
# tasks' expert demonstrations) and whose branch groups (the first stage's expert-push branches,
# half of each batch's frames, with the fifth stage's ranking losses) keep the answers about the
# future. Median p(touching) at contact on the oracle's multi-step episodes 0.19 -> 0.63, within-start
# ranking AUC on held-out branch groups 0.933 -> 0.932. Not shipped: on the multi-step rows it switches
# sooner but more often too early, and succeeds as often as the shipped model (28.0% vs 26.0%).
max_steps: 1500
max_minutes: 60
lr: 0.0001
warmup_steps: 50
eval_every: 500
eval_rows: 4096
rank_weight: 1.0
graded_rank_weight: 2.0
graded_rank_margin: 0.02
branch_group_prob: 0.5
rank_eval_groups: 500
aux_weight: 20.0
threads: 1
hue_augment: 0.5
