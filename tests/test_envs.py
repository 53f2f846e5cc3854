"""Env tests: jit/vmap, resting objects, MJX-vs-C parity, predicates, a physical grasp, IK."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from ddpgwb_jax.envs import OBS_DIM, TASKS, EnvConfig, make_env
from ddpgwb_jax.tasks import block_cup, common, cup_cup, stacking
from tests.rollouts import BATCH, HORIZON, actions, env_and_fns, place_object0

pytestmark = pytest.mark.slow  # MJX physics, rendering or compiles: minutes on a CPU

TASK_NAMES = list(TASKS)


def test_unknown_task_names_valid_ones():
    with pytest.raises(ValueError, match="valid tasks: stacking, block_cup, cup_cup"):
        make_env("stack")


def test_bad_substep_ratio_is_rejected():
    with pytest.raises(ValueError, match="multiple of sim_dt"):
        _ = EnvConfig(sim_dt=0.015).physics_steps


@pytest.mark.parametrize("task", TASK_NAMES)
def test_reset_step_jit_vmap_and_objects_rest(task):
    env, reset, rollout = env_and_fns(task)
    keys = jax.random.split(jax.random.key(1), BATCH)
    state = reset(keys)
    assert state.obs.shape == (BATCH, OBS_DIM)
    assert np.all(np.isfinite(state.obs))
    # distinct keys give distinct object placements, all on the sampled ranges
    obj_xy = np.asarray(state.obs[:, 8:10])
    assert len(np.unique(obj_xy.round(5), axis=0)) == BATCH
    assert np.all((obj_xy[:, 0] >= 0.4) & (obj_xy[:, 0] <= 0.7))
    assert np.all(np.abs(obj_xy[:, 1]) <= 0.15)
    start = np.asarray(state.obs)
    zeros = np.zeros((BATCH, HORIZON, 5), np.float32)
    for _ in range(8):  # 320 zero-action control steps = 19.2 s of simulated time
        state, (obs, _) = rollout(state, zeros)
    obs = np.asarray(obs[:, -1])
    assert np.all(np.isfinite(obs))
    assert np.all(np.asarray(state.t) == 8 * HORIZON)
    assert np.all(np.asarray(state.truncated))  # past the 100-step limit
    for sl in (slice(8, 11), slice(14, 17)):  # object positions stay put (< 2 mm)
        np.testing.assert_allclose(obs[:, sl], start[:, sl], atol=2e-3)
    np.testing.assert_allclose(obs[:, :3], start[:, :3], atol=5e-3)  # so does the hand


def test_reset_state_equals_a_fully_forwarded_one():
    """Reset computes positions only: a full forward adds nothing read, and episodes run alike."""
    env, reset, rollout = env_and_fns("stacking")
    state = reset(jax.random.split(jax.random.key(4), BATCH))
    full = jax.jit(jax.vmap(lambda d: mjx.forward(env.mjx_model, d)))(state.data)
    for field in ("xpos", "xmat", "site_xpos", "site_xmat", "geom_xpos", "geom_xmat", "cdof",
                  "subtree_com", "cam_xpos", "sensordata"):
        np.testing.assert_allclose(getattr(state.data, field), getattr(full, field), rtol=0,
                                   atol=1e-6, err_msg=field)  # (XLA fuses the two differently)
    moves = np.asarray(jax.random.uniform(jax.random.key(5), (BATCH, HORIZON, 5), minval=-1.0))
    _, (obs, _) = rollout(state, moves)
    _, (obs_full, _) = rollout(state.replace(data=full), moves)
    # Objects start exactly touching the table, so a box corner's contact can flip on one ulp of
    # its quaternion (forward renormalises it once more): the first steps may differ by a fraction
    # of a millimetre, and the episodes then run alike.
    gap = np.abs(np.asarray(obs) - np.asarray(obs_full)).max(axis=(0, 2))
    assert gap.max() < 5e-4 and gap[-10:].max() < 1e-5, gap


@pytest.mark.parametrize("task", TASK_NAMES)
def test_objects_rest_under_mujoco_c(task):
    env, reset, _ = env_and_fns(task)
    state = reset(jax.random.split(jax.random.key(2), BATCH))
    m, d = env.mj_model, mujoco.MjData(env.mj_model)
    d.qpos[:] = np.asarray(state.data.qpos[0])
    d.ctrl[:] = np.asarray(state.data.ctrl[0])
    obj = env.ids.object_body
    mujoco.mj_forward(m, d)
    start = d.xpos[obj].copy()
    for _ in range(2000):  # 20 s
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(d.xpos[obj], start, atol=2e-3)


@pytest.mark.parametrize("task", TASK_NAMES)
def test_mjx_matches_mujoco_c(task):
    """A few physics steps from the same mid-motion state agree between MJX and MuJoCo C."""
    env = make_env(task)
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[env.ids.arm_qpos] = env.home_qpos
    d.qpos[env.ids.finger_qpos] = 0.03
    for i, z in enumerate(env.spec.object_z):  # objects resting on the table, in contact
        a = env.ids.object_qpos[i]
        d.qpos[a : a + 3] = [0.45 + 0.15 * i, 0.05 - 0.1 * i, z - 0.0005]
    d.ctrl[:7] = env.home_qpos + 0.05  # the arm accelerates towards new targets
    d.ctrl[7] = 0.01
    mujoco.mj_forward(m, d)
    dx = mjx.put_data(m, d)
    step = jax.jit(mjx.step)
    for _ in range(5):
        mujoco.mj_step(m, d)
        dx = step(env.mjx_model, dx)
    np.testing.assert_allclose(np.asarray(dx.qpos), d.qpos, atol=2e-4)
    np.testing.assert_allclose(np.asarray(dx.qvel), d.qvel, atol=2e-2)


def _rot(axis_angle):
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis_angle[:3], float), axis_angle[3])
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return m


UPRIGHT = _rot([0, 0, 1, 0.3])
ON_SIDE = _rot([1, 0, 0, np.pi / 2])
LEANING = _rot([0, 1, 0, 0.5])


@pytest.mark.parametrize(
    "fn, pos0, pos1, mat1, expected",
    [
        (stacking.success, [0.5, 0.0, 0.075], [0.505, 0.005, 0.025], UPRIGHT, True),
        (stacking.success, [0.5, 0.0, 0.10], [0.5, 0.0, 0.025], UPRIGHT, False),  # held above
        (stacking.success, [0.53, 0.0, 0.025], [0.5, 0.0, 0.025], UPRIGHT, False),  # beside
        (block_cup.success, [0.6, 0.1, 0.031], [0.605, 0.1, 0.075], UPRIGHT, True),
        (block_cup.success, [0.6, 0.1, 0.2], [0.6, 0.1, 0.075], UPRIGHT, False),  # above rim
        (block_cup.success, [0.6, 0.1, 0.031], [0.6, 0.1, 0.075], LEANING, False),
        (cup_cup.success, [0.5, 0.0, 0.081], [0.502, 0.0, 0.075], UPRIGHT, True),
        (cup_cup.success, [0.5, 0.0, 0.17], [0.5, 0.0, 0.075], UPRIGHT, False),
        (common.cup_tipped, [0.5, 0.0, 0.025], [0.6, 0.0, 0.034], ON_SIDE, True),
        (common.cup_tipped, [0.5, 0.0, 0.025], [0.6, 0.0, 0.075], LEANING, False),
        (common.either_cup_tipped, [0.5, 0.0, 0.075], [0.6, 0.0, 0.034], ON_SIDE, True),
        (common.never, [0.5, 0.0, 0.025], [0.6, 0.0, 0.025], ON_SIDE, False),
    ],
)
def test_predicates_on_placed_states(fn, pos0, pos1, mat1, expected):
    pos = jnp.array([pos0, pos1], jnp.float32)
    mat = jnp.array([UPRIGHT, mat1], jnp.float32)
    assert bool(jax.jit(fn)(pos, mat)) is expected


def test_cup_on_its_side_terminates_through_the_env():
    env = make_env("block_cup")
    state = jax.jit(env.reset)(jax.random.key(3))
    a = int(env.ids.object_qpos[1])
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.array([1.0, 0, 0]), np.pi / 2)
    qpos = state.data.qpos.at[a : a + 7].set(jnp.array([0.6, 0.1, 0.034, *quat]))
    data = jax.jit(mjx.forward)(env.mjx_model, state.data.replace(qpos=qpos))
    done = env._finish(data, state.target, state.t)
    assert bool(done.failure) and bool(done.terminated) and not bool(done.success)
    assert float(done.reward) == 0.0


@pytest.mark.parametrize("task", TASK_NAMES)
def test_close_and_lift_holds_the_object(task):
    """Fingers close on an object between them; the arm lifts it and holds it up for 1.2 s."""
    env, reset, rollout = env_and_fns(task)
    state = reset(jax.random.split(jax.random.key(4), BATCH))
    grasp_z = env.spec.object_z[0] + (0.05 if task == "cup_cup" else 0.0)
    xyz = np.array([[0.5, -0.1, 0.0], [0.55, 0.0, 0.0], [0.6, 0.1, 0.0], [0.65, -0.05, 0.0]])
    xyz[:, 2] = env.spec.object_z[0]
    state = place_object0(env, state, xyz)
    # first move over each object, then descend, close, lift
    over = np.zeros((BATCH, HORIZON, 5), np.float32)
    for i, (x, y, _) in enumerate(xyz):
        d = np.array([x - 0.55, y - 0.0])
        n = int(np.ceil(np.max(np.abs(d)) / 0.024))
        over[i, :n, :2] = d / (0.024 * max(n, 1))
    state, _ = rollout(state, over)
    down = int(np.ceil((0.355 - grasp_z) / 0.024)) + 2
    plan = actions((down, [0, 0, -1, 0, 1]), (8, [0, 0, 0, 0, -1]), (40, [0, 0, 1, 0, -1]))
    state, _ = rollout(state, np.tile(plan, (BATCH, 1, 1)))
    lifted_z = np.asarray(state.obs[:, 10])
    hold = np.tile(actions((1, [0, 0, 0, 0, -1])), (BATCH, 1, 1))
    _, (hold_obs, _) = rollout(state, hold)
    obj_z = np.asarray(hold_obs[:, :, 10])
    assert np.all(lifted_z > env.spec.object_z[0] + 0.25), lifted_z  # 25 cm in the air
    # held for the whole 40 steps (2.4 s): never dropped more than 1 cm
    assert np.all(obj_z > lifted_z[:, None] - 0.01), obj_z.min(axis=1)
    assert np.all(np.asarray(hold_obs[:, :, 7]) > 1.0)  # the pads feel the grasp


def test_ik_reaches_targets_across_the_workspace():
    env, reset, rollout = env_and_fns("stacking")
    state = reset(jax.random.split(jax.random.key(5), BATCH))
    cfg = env.config
    # corners of the region where objects start, low and high: the iiwa reaches these exactly
    # (the clamp box's far top corners lie at the edge of its 0.82 m shoulder-to-wrist reach)
    corners = np.array(
        [[0.4, -0.15, 0.08], [0.7, 0.15, 0.08], [0.7, -0.15, 0.35], [0.4, 0.15, 0.35]]
    )
    start = np.array(cfg.start_pos)
    acts = np.zeros((BATCH, HORIZON, 5), np.float32)
    for i, c in enumerate(corners):
        n = int(np.ceil(np.max(np.abs(c - start)) / 0.024))
        acts[i, :n, :3] = (c - start) / (0.024 * n)
        acts[i, :n, 3] = 0.5 * (-1) ** i  # also turn the hand
    state, (obs, site) = rollout(state, acts)
    target = np.asarray(state.target)
    np.testing.assert_allclose(target[:, :3], corners, atol=1e-5)
    np.testing.assert_allclose(np.asarray(site[:, -1]), corners, atol=3e-3)
    np.testing.assert_allclose(np.asarray(obs[:, -1, 5]), target[:, 3], atol=0.02)  # yaw
    np.testing.assert_allclose(np.asarray(obs[:, -1, 3:5]), 0.0, atol=0.03)  # still down


@pytest.mark.parametrize("task", TASK_NAMES)
def test_scenes_carry_both_cameras_aimed_at_the_table(task):
    m = make_env(task).mj_model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for name in ("left", "right"):
        cam = m.camera(name)
        assert m.cam_fovy[cam.id] == pytest.approx(45.0)
        pos, forward = d.cam_xpos[cam.id], -d.cam_xmat[cam.id].reshape(3, 3)[:, 2]
        assert np.linalg.norm(pos - [0.55, 0, 0]) == pytest.approx(0.8, abs=1e-3)
        to_target = (np.array([0.55, 0, 0]) - pos) / np.linalg.norm(np.array([0.55, 0, 0]) - pos)
        np.testing.assert_allclose(forward, to_target, atol=1e-3)
        assert np.degrees(np.arcsin(-forward[2])) == pytest.approx(60.0, abs=0.1)


def test_object_pushed_off_the_table_is_flagged():
    env = make_env("stacking")
    state = jax.jit(env.reset)(jax.random.key(6))
    a = int(env.ids.object_qpos[0])
    for xyz, expected in (([1.2, 0.0, 0.025], True), ([0.6, 0.0, 0.025], False)):
        qpos = state.data.qpos.at[a : a + 3].set(jnp.array(xyz))
        data = jax.jit(mjx.kinematics)(env.mjx_model, state.data.replace(qpos=qpos))
        assert bool(env._finish(data, state.target, state.t).off_table) is expected


def test_diverged_physics_ends_the_episode_with_a_finite_observation():
    """MJX has no MuJoCo C instability reset: a NaN or runaway state must not reach the obs."""
    env, reset, rollout = env_and_fns("stacking")
    state = reset(jax.random.split(jax.random.key(8), BATCH))
    dof = int(env.ids.object_dof[0])  # object 0's free-joint velocity
    qvel = state.data.qvel.at[1, dof].set(jnp.nan).at[2, dof].set(2e10)
    start = np.asarray(state.obs)
    state, (obs, _) = rollout(state.replace(data=state.data.replace(qvel=qvel)),
                              np.zeros((BATCH, HORIZON, 5), np.float32))
    assert np.all(np.isfinite(np.asarray(obs)))
    np.testing.assert_array_equal(np.asarray(state.unstable), [False, True, True, False])
    np.testing.assert_array_equal(np.asarray(state.truncated), [False, True, True, False])
    assert not np.any(np.asarray(state.terminated)) and not np.any(np.asarray(state.reward))
    np.testing.assert_array_equal(np.asarray(obs[1:3, 0]), start[1:3])  # the last finite obs
    assert np.all(np.isfinite(np.asarray(state.data.qvel[np.array([0, 3])])))


def test_relative_features_are_the_offsets_the_controllers_steer_by():
    from ddpgwb_jax.envs.core import REL_SCALE, relative_features

    obs = np.zeros(OBS_DIM, np.float32)
    obs[0:3], obs[5] = (0.5, 0.1, 0.3), 0.2  # hand position and yaw
    obs[8:11], obs[13] = (0.55, 0.0, 0.025), -0.3  # object 0
    obs[14:17], obs[19] = (0.45, 0.05, 0.025), 0.4  # object 1
    f = np.asarray(relative_features(jnp.asarray(obs)))
    expected = [0.05 / REL_SCALE, -0.1 / REL_SCALE, -0.275 / REL_SCALE,
                -0.1 / REL_SCALE, 0.05 / REL_SCALE, 0.0, -0.5, 0.7]
    np.testing.assert_allclose(f, expected, rtol=1e-5, atol=1e-6)
    assert relative_features(jnp.zeros((4, 3, OBS_DIM))).shape == (4, 3, 8)


def _settle(env, poses, vel0=None, seconds=1.0):
    """MJX physics from objects placed at `poses` ([cases, 2, 3] centres, upright), the arm at
    home, every case in one vmapped program.

    Returns the objects' centres [cases, 2, 3] after `seconds`. `vel0` is object 0's start
    velocity per case ([cases, 3]).
    """
    poses = jnp.asarray(poses, jnp.float32)
    vel0 = jnp.zeros((len(poses), 3)) if vel0 is None else jnp.asarray(vel0, jnp.float32)
    state = env.reset_to(jnp.zeros((2, 2)), jnp.zeros(2))
    steps = round(seconds / env.config.sim_dt)

    def run(pose, vel):
        qpos, qvel = state.data.qpos, state.data.qvel
        for i in range(2):
            a = int(env.ids.object_qpos[i])
            qpos = qpos.at[a:a + 3].set(pose[i])
        a = int(env.ids.object_dof[0])
        data = state.data.replace(qpos=qpos, qvel=qvel.at[a:a + 3].set(vel))
        data, _ = jax.lax.scan(lambda d, _: (mjx.step(env.mjx_model, d), None), data, None,
                               length=steps)
        return data.xpos[env.ids.object_body]

    return np.asarray(jax.jit(jax.vmap(run))(poses, vel0))


def test_a_dropped_cube_stays_in_the_cup():
    """The blue cup's 1 mm walls and bottom collide through thicker boxes with the same inner
    faces: a cube let go at the release height (centred or off-centre), or thrown at a wall from
    inside the cup, stays inside."""
    env = make_env("block_cup")
    cup = [0.6, 0.0, 0.075]
    starts = [(0.6, 0.0, 0.21), (0.603, -0.003, 0.21), (0.6, 0.0, 0.12), (0.6, 0.0, 0.12)]
    vels = [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.5, 0.0, -0.5), (0.0, -0.6, 0.0)]
    ends = _settle(env, [[start, cup] for start in starts], vel0=vels)
    for start, vel, (cube, cup_now) in zip(starts, vels, ends, strict=True):
        assert abs(cube[2] - 0.026) < 0.004, (start, vel, cube)  # on the 1 mm bottom
        assert np.all(np.abs(cube[:2] - cup_now[:2]) < 0.029 - 0.025 + 0.002), (start, cube)
        assert abs(cup_now[2] - 0.075) < 0.002  # the cup still stands on the table


def test_a_lowered_cup_nests_in_the_other():
    """The green cup let go over the blue one settles on its bottom, 4 mm clear per side."""
    env = make_env("cup_cup")
    offsets = ((0.0, 0.0), (0.003, 0.002))
    ends = _settle(env, [[[0.6 + dx, dy, 0.235], [0.6, 0.0, 0.075]] for dx, dy in offsets])
    for green, blue in ends:
        assert abs(green[2] - 0.076) < 0.003, (green, blue)  # resting on the blue cup's bottom
        assert np.all(np.abs(green[:2] - blue[:2]) < 0.005), (green, blue)
        assert abs(blue[2] - 0.075) < 0.002


@pytest.mark.parametrize("task, cups", [("block_cup", ["object1"]),
                                        ("cup_cup", ["object0", "object1"])])
def test_cups_have_the_reference_mass_and_inertia(task, cups):
    m = make_env(task).mj_model
    for name in cups:
        body = m.body(name)
        assert body.mass[0] == pytest.approx(0.5)
        np.testing.assert_allclose(body.inertia, [8e-4] * 3)
        np.testing.assert_allclose(body.ipos, [0, 0, 0], atol=1e-12)  # centre of mass


def test_pad_gap_sets_where_the_closed_pads_stand():
    """EnvConfig.pad_gap moves only the pads and their touch sites; a 5 cm object keeps its
    20 N squeeze; the training config passes its pad_gap to the env."""
    from ddpgwb_jax import config
    from ddpgwb_jax.envs import core, iiwa
    from ddpgwb_jax.training import make_env_and_controllers

    scene = core.load_model("stacking.xml", EnvConfig())
    wide = core.load_model("stacking.xml", EnvConfig(pad_gap=0.02))
    pads = [scene.geom(f"pad_{s}").id for s in ("left", "right")]
    others = np.setdiff1d(np.arange(scene.ngeom), pads)
    np.testing.assert_allclose(wide.geom_pos[pads, 1] - scene.geom_pos[pads, 1], [0.01, -0.01])
    np.testing.assert_array_equal(wide.geom_pos[others], scene.geom_pos[others])
    grip = scene.actuator("gripper").id
    for model, gap in ((scene, 0.0), (wide, 0.02)):
        data = mujoco.MjData(model)
        travel = (iiwa.GRASPED_WIDTH - gap) / 2  # each finger's slide at a 5 cm object
        data.qpos[model.joint("finger_left").qposadr[0]] = travel
        data.qpos[model.joint("finger_right").qposadr[0]] = travel
        mujoco.mj_forward(model, data)
        axis = data.xmat[model.body("hand").id].reshape(3, 3)[:, 1]
        y = data.geom_xpos[pads] @ axis
        inner = abs(y[0] - y[1]) - 2 * model.geom_size[pads[0], 1]
        assert inner == pytest.approx(iiwa.GRASPED_WIDTH, abs=1e-6)  # the faces at 5 cm
        data.ctrl[grip] = 0.0  # closing: the servo's pull at that object
        mujoco.mj_forward(model, data)
        assert data.actuator_force[grip] == pytest.approx(-20.0, abs=0.5)
    with pytest.raises(ValueError, match=r"pad_gap must be in \[0, 0.04\] m, got 0.05"):
        core.load_model("stacking.xml", EnvConfig(pad_gap=0.05))
    cfg, _ = config.resolve_run(["pad_gap=0.02"])
    env, _ = make_env_and_controllers(cfg)
    assert env.config.pad_gap == 0.02
    np.testing.assert_array_equal(env.mj_model.geom_pos[pads], wide.geom_pos[pads])
    with pytest.raises(ValueError, match=r"pad_gap must be in \[0, 0.04\] m, got -0.01"):
        config.resolve_run(["pad_gap=-0.01"])


def test_ls_iterations_sets_only_the_line_search():
    """EnvConfig.ls_iterations changes the solver's line search and nothing else of the model;
    0 keeps the scene's; the training config passes it to the env and refuses a bad one."""
    from ddpgwb_jax import config
    from ddpgwb_jax.envs import core
    from ddpgwb_jax.training import make_env_and_controllers

    scene = core.load_model("cup_cup.xml", EnvConfig())
    assert scene.opt.ls_iterations == 30  # the cup scenes' own (assets/scenes/cup_solver.xml)
    fast = core.load_model("cup_cup.xml", EnvConfig(ls_iterations=6))
    assert fast.opt.ls_iterations == 6
    for name in ("iterations", "tolerance", "ls_tolerance", "timestep", "cone", "solver"):
        assert getattr(fast.opt, name) == getattr(scene.opt, name), name
    np.testing.assert_array_equal(fast.geom_pos, scene.geom_pos)
    cfg, _ = config.resolve_run(["task=cup_cup", "ls_iterations=6"])
    env, _ = make_env_and_controllers(cfg)
    assert env.config.ls_iterations == 6 and env.mjx_model.opt.ls_iterations == 6
    for bad in ("-1", "2.5"):
        with pytest.raises(ValueError, match="ls_iterations"):
            config.resolve_run([f"ls_iterations={bad}"])
    with pytest.raises(ValueError, match=r"ls_iterations must be a whole number >= 0"):
        core.load_model("stacking.xml", EnvConfig(ls_iterations=-2))
    # the run's physics settings are one list: fields of the env, training and evaluate configs
    # with the scene's defaults, and what EnvConfig.of_run carries over
    from ddpgwb_jax.evaluate import EvaluateConfig
    from ddpgwb_jax.names import RUN_PHYSICS

    for kind in (EnvConfig, config.TrainConfig, EvaluateConfig):
        assert {k: getattr(kind(), k) for k in RUN_PHYSICS} == RUN_PHYSICS, kind
    assert EnvConfig.of_run(cfg, 7) == EnvConfig(episode_length=7, ls_iterations=6)
