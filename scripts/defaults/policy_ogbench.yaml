# The shipped OGBench stacking base policy (scripts/build_default_models.sh, twelfth session): the
# default network with LangTable's auxiliary target, here the four cubes' positions predicted from
# the image features (training only), on 300 expert demonstrations, 12,000 steps of 64 windows
# (about 13 epochs; 83 minutes on one thread beside two other jobs). docs/base-policy.md: 7/50 =
# 14% alone on stack_blue_yellow, where the 100-demonstration recipe without the target gave 0/20.
max_steps: 12000
max_minutes: 100
threads: 1
aux_state_keys: [cube_pos]
aux_weight: 1.0
