"""The models shipped inside the package, and the defaults the CLI takes from them.

``swmctl ask``, ``plan`` and ``eval`` work without ``--model`` / ``--policy``: the world comes
from the task name (``plan``, ``eval``) or the image size (``ask``: 180x320 is a LangTable
camera frame, 224x224 an OGBench one), and the checkpoint from this folder:

- ``swm_<world>/``: the embedded world model of each world;
- ``policy_<task>/``: the base diffusion policy of a task, where one is shipped, and
  ``policy_<task>_ood/`` the one trained on the task's out-of-distribution scene (``--ood``);
- ``avd_<world>/``: the video-diffusion (AVD) baseline of a world, where one is shipped
  (``swmctl eval --planner avd`` without ``--avd``).

Each is an ordinary checkpoint folder (safetensors weights, config.json, a README.md model card
with its data, training time and measured numbers), loaded with the same code as a user's own
runs. ``scripts/build_default_models.sh`` rebuilds all of them from scratch with fixed seeds.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from swmctl.errors import SwmctlError

PACKAGE_ROOT = Path(__file__).resolve().parent


def root() -> Path:
    """The folder of shipped checkpoints: this package folder, or $SWMCTL_PRETRAINED (a lab's
    own set of defaults, or a test's)."""
    env = os.environ.get("SWMCTL_PRETRAINED")
    return Path(env) if env else PACKAGE_ROOT

# camera frame (H, W) -> world: the two worlds' cameras differ in size, so an image names its world
CAMERA_SIZES: dict[tuple[int, int], str] = {(180, 320): "langtable", (224, 224): "ogbench"}


@dataclass(frozen=True)
class Shipped:
    """One shipped checkpoint: what it is and where it lies."""

    kind: str  # "world model" | "base policy" | "AVD baseline"
    world: str
    task: str | None  # the policy's task; None for a world model
    path: Path
    ood: bool = False  # a base policy trained on the task's out-of-distribution scene


def _is_checkpoint(folder: Path) -> bool:
    return (folder / "config.json").is_file() and (folder / "model.safetensors").is_file()


def world_model_path(world: str) -> Path | None:
    """The shipped world model of ``world``, or None if none is shipped."""
    folder = root() / f"swm_{world}"
    return folder if _is_checkpoint(folder) else None


OOD_SUFFIX = "_ood"  # policy_<task>_ood: the base of the task's OOD scene (the table's <task>_ood row)


def policy_path(task: str, ood: bool = False) -> Path | None:
    """The shipped base policy of ``task`` (of its OOD scene with ``ood``), or None if none is shipped."""
    folder = root() / f"policy_{task}{OOD_SUFFIX if ood else ''}"
    return folder if _is_checkpoint(folder) else None


def avd_path(world: str) -> Path | None:
    """The shipped AVD baseline of ``world``, or None if none is shipped."""
    folder = root() / f"avd_{world}"
    return folder if _is_checkpoint(folder) else None


def world_of_task(task: str) -> str:
    """The world whose task grammar accepts ``task``. Both accept ``reach_blue_cube`` (OGBench
    also reads "blue_cube" as its blue cube); LangTable wins, since OGBench's own task names
    leave out "cube" (reach_blue, stack_blue_yellow)."""
    from swmctl.envs.langtable.tasks import parse_task as parse_langtable
    from swmctl.envs.ogbench_cube.tasks import parse_task as parse_ogbench

    worlds = []
    for world, parse in (("langtable", parse_langtable), ("ogbench", parse_ogbench)):
        try:
            parse(task)
        except SwmctlError:
            continue
        worlds.append(world)
    if not worlds:
        raise SwmctlError(f"unknown task {task!r}: LangTable tasks look like reach_blue_cube, "
                          "push_red_moon_to_blue_cube, separate_green_star; OGBench ones reach_red, stack_blue_yellow")
    return worlds[0]


def world_of_image(height: int, width: int) -> str:
    """The world whose camera renders ``height`` x ``width`` frames."""
    world = CAMERA_SIZES.get((int(height), int(width)))
    if world is None:
        sizes = ", ".join(f"{h}x{w} {name}" for (h, w), name in CAMERA_SIZES.items())
        raise SwmctlError(f"cannot tell the world from a {height}x{width} image (camera frames: {sizes}); "
                          "pass --world or --model")
    return world


def default_world_model(world: str) -> Path:
    """The shipped world model of ``world``; a one-line error naming how to make one if none is."""
    path = world_model_path(world)
    if path is None:
        raise SwmctlError(f"no world model is shipped for {world}: pass --model RUN_DIR "
                          "(train one with 'swmctl train', or rebuild the defaults with scripts/build_default_models.sh)")
    return path


def shipped() -> list[Shipped]:
    """Every checkpoint in the package, world models first."""
    out = []
    for folder in sorted(root().glob("swm_*")):
        if _is_checkpoint(folder):
            out.append(Shipped("world model", folder.name[len("swm_"):], None, folder))
    for folder in sorted(root().glob("policy_*")):
        if _is_checkpoint(folder):
            task = folder.name[len("policy_"):]
            ood = task.endswith(OOD_SUFFIX)
            task = task.removesuffix(OOD_SUFFIX)
            out.append(Shipped("base policy", world_of_task(task), task, folder, ood))
    for folder in sorted(root().glob("avd_*")):
        if _is_checkpoint(folder):
            out.append(Shipped("AVD baseline", folder.name[len("avd_"):], None, folder))
    return out


__all__ = ["CAMERA_SIZES", "OOD_SUFFIX", "PACKAGE_ROOT", "Shipped", "avd_path", "default_world_model", "policy_path", "root", "shipped", "world_model_path",
           "world_of_image", "world_of_task"]
