"""Contact predicates on constructed physics states (qpos set by hand, then mj_forward)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("ogbench")

from swmctl.envs.ogbench_cube.env import make_cube_env  # noqa: E402
from swmctl.envs.ogbench_cube.predicates import ContactModel, compute_states, on_top, task_success  # noqa: E402
from swmctl.envs.ogbench_cube.tasks import parse_task  # noqa: E402

HALF = 0.02  # cube half side


@pytest.fixture(scope="module")
def base() -> tuple[ContactModel, np.ndarray, np.ndarray]:
    env = make_cube_env()
    _, info = env.reset(seed=0)
    return ContactModel(env._model), info["qpos"].copy(), info["qvel"].copy()


def _place(cm: ContactModel, qpos: np.ndarray, i: int, xyz: tuple[float, float, float]) -> None:
    a = cm.cube_qadr[i]
    qpos[a: a + 3] = xyz
    qpos[a + 3: a + 7] = (1.0, 0.0, 0.0, 0.0)


def _spread(cm: ContactModel, qpos: np.ndarray) -> None:
    for i, y in enumerate((-0.25, -0.1, 0.1, 0.25)):
        _place(cm, qpos, i, (0.55, y, HALF))


def test_free_cubes_touch_nothing(base) -> None:
    cm, qpos, qvel = base
    q = qpos.copy()
    _spread(cm, q)
    st = cm.step_state(q, qvel)
    assert not st["cube_touching"].any() and not st["gripper_touching"].any() and not st["grasped"].any()
    assert st["gripper_opening"] > 0.95  # reset opens the gripper
    np.testing.assert_allclose(st["cube_pos"][1], (0.55, -0.1, HALF), atol=1e-6)


def test_on_top_and_stack_success(base) -> None:
    cm, qpos, qvel = base
    q = qpos.copy()
    _spread(cm, q)
    _place(cm, q, 1, (0.40, 0.0, HALF))          # blue on the floor
    _place(cm, q, 0, (0.40, 0.005, 3 * HALF - 0.0005))  # red on blue, 0.5 mm overlap
    st = cm.step_state(q, qvel)
    t = st["cube_touching"]
    assert t[0, 1] and t[1, 0] and not t[0, 2] and not np.diag(t).any() and (t == t.T).all()
    assert on_top(st["cube_pos"], t, 0, 1) and not on_top(st["cube_pos"], t, 1, 0)
    assert task_success(parse_task("stack_red_blue"), st["cube_pos"], t, st["pad_touching"])
    assert not task_success(parse_task("stack_blue_red"), st["cube_pos"], t, st["pad_touching"])
    assert not task_success(parse_task("stack_red_green"), st["cube_pos"], t, st["pad_touching"])
    # Side by side and touching: touching, but not on top and no stack success.
    _place(cm, q, 0, (0.40, 2 * HALF - 0.0005, HALF))
    st = cm.step_state(q, qvel)
    assert st["cube_touching"][0, 1] and not on_top(st["cube_pos"], st["cube_touching"], 0, 1)
    assert not task_success(parse_task("stack_red_blue"), st["cube_pos"], st["cube_touching"], st["pad_touching"])


def _pad_box(cm: ContactModel, name: str) -> tuple[np.ndarray, float]:
    """World centre and lowest z of a pad geom of the current scratch state."""
    g = cm.model.geom(name).id
    c = cm.data.geom_xpos[g].copy()
    r = cm.data.geom_xmat[g].reshape(3, 3)
    ext_z = float(np.abs(r[2]) @ cm.model.geom_size[g])
    return c, c[2] - ext_z


def test_touching_one_pad_is_not_grasped(base) -> None:
    cm, qpos, qvel = base
    q = qpos.copy()
    _spread(cm, q)
    cm.forward(q, qvel)
    c, low = _pad_box(cm, "ur5e/robotiq/left_pad1")
    _place(cm, q, 2, (c[0], c[1], low - HALF + 0.001))  # yellow just under the left pad
    st = cm.step_state(q, qvel)
    assert st["gripper_touching"][2] and st["pad_touching"][2] and not st["grasped"][2]
    assert not st["gripper_touching"][[0, 1, 3]].any()
    assert task_success(parse_task("reach_yellow"), st["cube_pos"], st["cube_touching"], st["pad_touching"])
    assert not task_success(parse_task("reach_red"), st["cube_pos"], st["cube_touching"], st["pad_touching"])


def test_grasp_from_expert_then_moved_away(base) -> None:
    # A real grasp (the finger linkage only closes in simulation): the stack expert's episode.
    from swmctl.envs import CollectConfig
    from swmctl.envs.ogbench_cube.world import WORLD, simulate

    cm = base[0]
    cfg = WORLD.check_config(CollectConfig(env="ogbench", policy="expert", task="stack_blue_yellow", max_steps=30))
    sim = simulate(cfg, 0)
    g = sim.states["grasped"]
    assert g[:, 1].any(), "the expert never grasped the blue cube in 30 steps"
    assert not g[:, [0, 2, 3]].any()
    assert sim.states["gripper_touching"][g[:, 1], 1].all()  # grasped implies touching
    assert not g[0].any() and not sim.states["gripper_touching"][0].any()
    t = int(np.argmax(g[:, 1]))
    assert sim.states["gripper_opening"][t] < sim.states["gripper_opening"][0]  # it closed to grasp
    # Same state with the blue cube moved 15 cm sideways: neither grasped nor touched.
    q, v = sim.states["qpos"][t].copy(), sim.states["qvel"][t].copy()
    st = cm.step_state(q, v)
    assert st["grasped"][1] and st["pad_touching"][1]
    a = cm.cube_qadr[1]
    q[a: a + 3] = (0.3, -0.3 if q[a + 1] > 0 else 0.3, HALF)
    st = cm.step_state(q, v)
    assert not st["grasped"][1] and not st["gripper_touching"][1] and not st["pad_touching"][1]


def test_compute_states_schema(base) -> None:
    cm, qpos, qvel = base
    qs = np.stack([qpos, qpos]), np.stack([qvel, qvel])
    states, pads = compute_states(cm.model, *qs)
    want = {"gripper_pos": ((2, 3), np.float32), "gripper_opening": ((2,), np.float32),
            "cube_pos": ((2, 4, 3), np.float32), "cube_yaw": ((2, 4), np.float32), "grasped": ((2, 4), np.bool_),
            "gripper_touching": ((2, 4), np.bool_), "cube_touching": ((2, 4, 4), np.bool_),
            "qpos": ((2, cm.model.nq), np.float64), "qvel": ((2, cm.model.nv), np.float64)}
    assert set(states) == set(want)
    for k, (shape, dtype) in want.items():
        assert states[k].shape == shape and states[k].dtype == dtype, k
    assert pads.shape == (2, 4) and pads.dtype == np.bool_
