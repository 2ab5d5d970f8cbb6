# The shipped LangTable world model (scripts/build_default_models.sh). Half of each batch's
# frames are whole branch question groups with the pairwise ranking loss (docs/world-model.md).
max_minutes: 60
eval_every: 500
eval_rows: 2048
rank_weight: 1.0
branch_group_prob: 0.5
rank_eval_groups: 500
aux_weight: 20.0
threads: 1
# The colour prior (issue 16): colour words mean their CSS4 hue, half the frames hue-rotated
# (never into a named block colour); OOD accuracy 0.785 -> 0.887 at equal in-distribution accuracy.
hue_augment: 0.5
model: {colour_prior: true}
