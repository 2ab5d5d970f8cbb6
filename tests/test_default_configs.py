"""Every training YAML that scripts/build_default_models.sh (and the docs' recipes) use loads into
its config class and passes its checks, so a typo in a shipped recipe fails here, not hours into a build."""

from pathlib import Path

import pytest

DEFAULTS = Path(__file__).resolve().parents[1] / "scripts" / "defaults"


@pytest.mark.parametrize("path", sorted(DEFAULTS.glob("*.yaml")), ids=lambda p: p.name)
def test_default_training_yaml_loads_and_checks(path):
    from swmctl.avd.config import AVDConfig, AVDTrainConfig
    from swmctl.model.train import TrainConfig
    from swmctl.policies.config import PolicyTrainConfig
    from swmctl.policies.idql_train import IDQLTrainConfig

    # the file name's first word names the kind; each from_yaml runs its class's checks
    config_class = {"swm": TrainConfig, "policy": PolicyTrainConfig, "idql": IDQLTrainConfig, "avd": AVDTrainConfig}
    kind = path.stem.split("_")[0]
    if kind not in config_class:
        pytest.fail(f"{path.name}: a defaults YAML must start with one of {', '.join(f'{k}_' for k in config_class)}")
    cfg = config_class[kind].from_yaml(path)
    assert cfg.max_minutes > 0
    if kind == "avd":  # the network options also pass the model's own checks (channels vs groups, ...)
        AVDConfig.from_dict({**AVDConfig().to_dict(), **cfg.model}).check()


def test_the_zero_horizon_recipe_keeps_the_ranking_losses():
    from swmctl.model.train import TrainConfig

    cfg = TrainConfig.from_yaml(DEFAULTS / "swm_langtable_finetune5.yaml")
    # its branch groups anchor the answers about the future (docs/world-model.md)
    assert cfg.branch_group_prob == 0.5 and cfg.rank_weight > 0 and cfg.graded_rank_weight > 0
