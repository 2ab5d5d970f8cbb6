# The shipped OGBench base policy (scripts/build_default_models.sh): the default recipe of
# docs/base-policy.md with a 30-minute budget on one thread.
max_minutes: 30
threads: 1
