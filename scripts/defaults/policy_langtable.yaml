# The shipped LangTable base policy (scripts/build_default_models.sh): the default network with an
# auxiliary target that predicts the 8 blocks' xy from the image features (training only), trained
# on 1,800 expert demonstrations for 45 minutes on one thread (docs/base-policy.md: 28% alone, where
# 300 demonstrations without the target gave 0%).
max_minutes: 45
threads: 1
aux_state_keys: [block_xy]
aux_weight: 1.0
