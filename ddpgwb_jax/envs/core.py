"""Batched MJX manipulation environments: config, state, and the pure reset/step functions.

One `Env` serves all three tasks; what differs per task (scene file, how far apart objects start,
success and failure predicates) lives in a small `TaskSpec` in the task's own module.
`reset` and `step` are pure, jit- and vmap-able, and `step` never auto-resets: the rollout builds
its transition from the true next state, then resets where an episode ended.
"""

import dataclasses
from typing import Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from ddpgwb_jax._mjx import mjx
from ddpgwb_jax.envs import iiwa
from ddpgwb_jax.names import RUN_PHYSICS, check_ls_iterations
from ddpgwb_jax.obs_layout import (
    ACT_DIM,
    EE_POS,
    EE_YAW,
    OBJ0_POS,
    OBJ0_YAW,
    OBJ1_POS,
    OBJ1_YAW,
    OBS_DIM,
    one,
)

# Typical centre and spread of each observation entry (hand position, hand roll/pitch/yaw,
# opening, finger force, then each object's position and roll/pitch/yaw): a fixed input scaling
# for the networks (`agent.obs_norm`), from the workspace, the opening range and the grip force.
_POS_C, _POS_S = (0.55, 0.0, 0.2), (0.2, 0.2, 0.2)
_OBJ_C, _OBJ_S = (0.55, 0.0, 0.05), (0.15, 0.15, 0.1)
OBS_CENTER = np.array([*_POS_C, 0, 0, 0, 0.2, 0.0, *_OBJ_C, 0, 0, 0, *_OBJ_C, 0, 0, 0],
                      np.float32)
OBS_SCALE = np.array([*_POS_S, 1, 1, 1, 0.2, 5.0, *_OBJ_S, 1, 1, 1, *_OBJ_S, 1, 1, 1],
                     np.float32)
# Offsets the base controllers steer by, as extra network inputs (`agent.rel_features`): object 0
# minus the hand and object 1 minus object 0 (positions, in units of REL_SCALE metres), then the
# same two yaw differences (rad).
REL_SCALE = 0.05
# MuJoCo C resets a simulation whose qpos or qvel turns non-finite or exceeds this (mjMAXVAL);
# MJX does not, so `step` ends such an episode itself (see `EnvState.unstable`).
MAX_STATE_VALUE = 1e10


def relative_features(obs: jax.Array) -> jax.Array:
    """[..., 20] state observation -> [..., 8] hand-to-object and object-to-target offsets."""
    ee, obj0, obj1 = obs[..., EE_POS], obs[..., OBJ0_POS], obs[..., OBJ1_POS]
    yaw_ee, yaw0, yaw1 = (obs[..., one(i)] for i in (EE_YAW, OBJ0_YAW, OBJ1_YAW))
    return jnp.concatenate([(obj0 - ee) / REL_SCALE, (obj1 - obj0) / REL_SCALE,
                            yaw0 - yaw_ee, yaw1 - yaw0], axis=-1)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Environment settings; defaults follow the paper's PyBullet tasks."""

    episode_length: int = 100  # control steps before truncation
    ctrl_substeps: int = 3  # target updates (and IK solves) per control step
    substep_dt: float = 0.02  # seconds per control substep (3 x 0.02 s = one 0.06 s step)
    sim_dt: float = 0.01  # physics timestep; grasps hold and stacks stand at 10 ms
    pos_step: float = 0.008  # end-effector target change per substep for |a| = 1 (m)
    yaw_step: float = 0.05  # yaw target change per substep for |a| = 1 (rad)
    grip_step: float = 0.1  # gripper opening target change per substep for |a| = 1
    max_joint_speed: float = 1.0  # rad/s, arm joint target rate limit
    # Workspace clamp of the grasp point (between the fingertips): the reference task's clamp of
    # its hand, z in [0.25, 0.65], and its start height 0.6, mapped by `iiwa.ref_height` (the
    # floor no lower than the fingertips on the table, `iiwa.GRASP_FLOOR`).
    workspace_low: tuple[float, float, float] = (
        0.35, -0.2, max(iiwa.ref_height(0.25), iiwa.GRASP_FLOOR))
    workspace_high: tuple[float, float, float] = (0.75, 0.2, iiwa.ref_height(0.65))
    start_pos: tuple[float, float, float] = (0.55, 0.0, iiwa.ref_height(0.6))
    max_yaw: float = 1.6  # hand yaw target clamp (rad); the gripper is symmetric under pi
    object_x: tuple[float, float] = (0.4, 0.7)
    object_y: tuple[float, float] = (-0.15, 0.15)
    object_yaw: float = float(np.pi / 4)
    impl: str = "jax"  # MJX backend ("jax"; "warp" where mujoco_warp is installed)
    pad_gap: float = 0.0  # m between the closed pads (iiwa.widen_pads); 0: they touch (the scene)
    # the constraint solver's line-search iterations per Newton iteration (0: the scene's, 30 in
    # the cup scenes); fewer make a cup step faster (BENCHMARKS.md, "The line search")
    ls_iterations: int = 0

    @classmethod
    def of_run(cls, cfg, episode_length: int) -> "EnvConfig":
        """The env of a run or an evaluation: `episode_length` steps, the RUN_PHYSICS of `cfg`."""
        return cls(episode_length=episode_length, **{k: getattr(cfg, k) for k in RUN_PHYSICS})

    @property
    def physics_steps(self) -> int:
        """Physics steps of sim_dt per substep; raises ValueError unless a whole number."""
        n = round(self.substep_dt / self.sim_dt)
        if n < 1 or abs(n * self.sim_dt - self.substep_dt) > 1e-9:
            raise ValueError(
                f"substep_dt {self.substep_dt} must be a multiple of sim_dt {self.sim_dt}")
        return n


class TaskSpec(NamedTuple):
    """What makes a task a task."""

    scene: str  # file name under assets/scenes
    object_z: tuple[float, float]  # resting height of each object's centre
    min_separation: float  # centre distance below which sampled objects overlap
    # (obj_pos [2, 3], obj_xmat [2, 9]) -> bool
    success_fn: Callable[[jax.Array, jax.Array], jax.Array]
    failure_fn: Callable[[jax.Array, jax.Array], jax.Array]  # same args -> bool (e.g. cup tipped)


@struct.dataclass
class EnvState:
    """Everything an env carries between steps (one env; vmap adds a leading axis)."""

    data: mjx.Data
    obs: jax.Array  # [20]
    reward: jax.Array  # [] 1.0 on success else 0.0
    terminated: jax.Array  # [] bool: success or failure (no bootstrap)
    truncated: jax.Array  # [] bool: step limit reached (bootstrap)
    t: jax.Array  # [] int32 control steps since reset
    target: jax.Array  # [5] grasp-point target x, y, z, yaw, gripper opening
    success: jax.Array  # [] bool
    failure: jax.Array  # [] bool: cup tipped over
    off_table: jax.Array  # [] bool: an object left the table
    # [] bool: the physics diverged in this step (qpos/qvel non-finite or beyond MAX_STATE_VALUE);
    # the episode ends truncated, `obs` keeps the last finite observation, and `data` must not be
    # stepped again (the rollout resets it like any finished episode)
    unstable: jax.Array


def load_model(scene: str, config: EnvConfig) -> mujoco.MjModel:
    """Loads a scene from assets/scenes; applies the config's timestep, line search and pad gap."""
    path = iiwa.SCENES_DIR / scene
    if not path.is_file():
        raise FileNotFoundError(f"scene file not found: {path}")
    model = mujoco.MjModel.from_xml_path(str(path))
    model.opt.timestep = config.sim_dt
    if check_ls_iterations(config.ls_iterations) > 0:  # 0: the scene's own
        model.opt.ls_iterations = config.ls_iterations
    return iiwa.widen_pads(model, config.pad_gap)


def physics_step(m: mjx.Model, d: mjx.Data, ctrl: jax.Array, n_steps: int) -> mjx.Data:
    """Steps MJX physics `n_steps` times with a fixed control (inside `lax.scan`)."""

    def body(d, _):
        return mjx.step(m, d), None

    d = d.replace(ctrl=ctrl)
    d, _ = jax.lax.scan(body, d, None, length=n_steps)
    return d


def place(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """The position-dependent quantities of a state at rest: poses, Jacobian terms, cameras.

    A first state needs no more: its observation, the first IK solve and the renderer read only
    these, every `mjx.step` recomputes the rest (velocities, contacts, forces) from qpos, qvel and
    ctrl, and at rest with the gripper open the pad sensors read the zeros `make_data` holds. A
    full `mjx.forward` here would cost as much as a physics step to compile and to run, and
    training resets every env at every step (keeping the fresh state only where one ended).
    """
    return mjx.camlight(m, mjx.com_pos(m, mjx.kinematics(m, d)))


class Env:
    """A batched-friendly MJX env; holds only static data, its methods are pure functions.

    Do not jit the methods; jit the function that calls them (jit at the top).
    """

    def __init__(self, name: str, spec: TaskSpec, config: EnvConfig | None = None):
        self.name = name
        self.spec = spec
        self.config = config or EnvConfig()
        self.mj_model = load_model(spec.scene, self.config)
        self.ids = iiwa.robot_ids(self.mj_model)
        self.mjx_model = mjx.put_model(self.mj_model, impl=self.config.impl)
        self.home_qpos = iiwa.solve_home_qpos(self.mj_model, self.ids, self.config.start_pos)
        table = self.mj_model.geom("table")  # the table's extent comes from the scene itself
        self.table_xy = (np.array(table.pos[:2]), np.array(table.size[:2]))
        self.obs_dim, self.act_dim = OBS_DIM, ACT_DIM
        self.obs_scale = (OBS_CENTER, OBS_SCALE)
        self.obs_features = relative_features

    # ------------------------------------------------------------------ reset
    def sample_object_poses(self, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Object xy [2, 2] and yaw [2], resampled (16 tries) until the two do not overlap."""
        cfg = self.config
        key_xy, key_yaw = jax.random.split(key)
        n_tries = 16
        lo = jnp.array([cfg.object_x[0], cfg.object_y[0]])
        hi = jnp.array([cfg.object_x[1], cfg.object_y[1]])
        xy = jax.random.uniform(key_xy, (n_tries + 1, 2), minval=lo, maxval=hi)
        yaw = jax.random.uniform(key_yaw, (2,), minval=-cfg.object_yaw, maxval=cfg.object_yaw)
        far = jnp.linalg.norm(xy[1:] - xy[0], axis=-1) >= self.spec.min_separation
        second = xy[1 + jnp.argmax(far)]
        return jnp.stack([xy[0], second]), yaw

    def reset(self, key: jax.Array) -> EnvState:
        """Samples a new episode. Args: key: PRNG key. Returns: the first EnvState."""
        return self.reset_to(*self.sample_object_poses(key))

    def reset_to(self, xy: jax.Array, yaw: jax.Array) -> EnvState:
        """Starts an episode with the objects at given poses (tests, demos, fixed starts).

        Args:
          xy: [2, 2] object centre x, y.
          yaw: [2] object yaw.

        Returns:
          The first EnvState: arm at home, gripper open, objects resting on the table.
        """
        cfg, ids = self.config, self.ids
        qpos = jnp.asarray(self.mj_model.qpos0, dtype=jnp.float32)
        qpos = qpos.at[ids.arm_qpos].set(jnp.asarray(self.home_qpos, dtype=jnp.float32))
        qpos = qpos.at[ids.finger_qpos].set(iiwa.FINGER_TRAVEL)
        for i in range(2):
            quat = jnp.stack([jnp.cos(yaw[i] / 2), 0.0, 0.0, jnp.sin(yaw[i] / 2)])
            pose = jnp.concatenate([xy[i], jnp.array([self.spec.object_z[i]]), quat])
            qpos = jax.lax.dynamic_update_slice(qpos, pose, (int(ids.object_qpos[i]),))
        target = jnp.array([*cfg.start_pos, 0.0, iiwa.OPENING_MAX])
        ctrl = jnp.concatenate([qpos[ids.arm_qpos], jnp.full((1,), iiwa.FINGER_TRAVEL)])
        data = mjx.make_data(self.mjx_model, impl=cfg.impl).replace(qpos=qpos, ctrl=ctrl)
        return self._finish(place(self.mjx_model, data), target, jnp.int32(0))

    # ------------------------------------------------------------------- step
    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """Advances one control step (ctrl_substeps x (target update, IK, physics)).

        Args:
          state: current state (not done; callers reset finished episodes themselves).
          action: [5] in [-1, 1]: dx, dy, dz, dyaw, dgrip.

        Returns:
          The next EnvState.
        """
        chex.assert_shape(action, (ACT_DIM,))
        cfg, ids = self.config, self.ids
        action = jnp.clip(action, -1.0, 1.0)
        scale = jnp.array([cfg.pos_step] * 3 + [cfg.yaw_step, cfg.grip_step])
        low = jnp.array([*cfg.workspace_low, -cfg.max_yaw, 0.0])
        high = jnp.array([*cfg.workspace_high, cfg.max_yaw, iiwa.OPENING_MAX])
        max_dq = cfg.max_joint_speed * cfg.substep_dt

        def substep(carry, _):
            data, target = carry
            target = jnp.clip(target + scale * action, low, high)
            q_des = iiwa.ik_step(self.mjx_model, data, ids, target[:3], target[3], max_dq)
            finger = target[4] / iiwa.OPENING_MAX * iiwa.FINGER_TRAVEL
            ctrl = jnp.concatenate([q_des, finger[None]])
            data = physics_step(self.mjx_model, data, ctrl, cfg.physics_steps)
            return (data, target), None

        (data, target), _ = jax.lax.scan(
            substep, (state.data, state.target), None, length=cfg.ctrl_substeps
        )
        return self._finish(data, target, state.t + 1, last_obs=state.obs)

    # -------------------------------------------------------------- internals
    def _finish(self, data: mjx.Data, target: jax.Array, t: jax.Array,
                last_obs: jax.Array | None = None) -> EnvState:
        """The EnvState of `data`.

        `last_obs` (the step's previous observation) turns on the divergence check, which a
        reset state does not need.
        """
        obj_pos = data.xpos[self.ids.object_body]
        obj_xmat = data.xmat[self.ids.object_body].reshape(2, 9)
        obs = self.observe(data)
        unstable = jnp.zeros((), bool)
        if last_obs is not None:
            def sane(x):
                return jnp.all(jnp.abs(x) <= MAX_STATE_VALUE)  # False for NaN too
            unstable = ~(sane(data.qpos) & sane(data.qvel) & jnp.all(jnp.isfinite(obs)))
            obs = jnp.where(unstable, last_obs, obs)
        success = self.spec.success_fn(obj_pos, obj_xmat) & ~unstable
        failure = self.spec.failure_fn(obj_pos, obj_xmat) & ~success & ~unstable
        centre, half = self.table_xy
        outside = jnp.any(jnp.abs(obj_pos[:, :2] - centre) > half, axis=-1)
        off_table = jnp.any(outside | (obj_pos[:, 2] < -0.05))
        return EnvState(
            data=data,
            obs=obs,
            reward=success.astype(jnp.float32),
            terminated=success | failure,
            truncated=(t >= self.config.episode_length) | unstable,
            t=t,
            target=target,
            success=success,
            failure=failure,
            off_table=off_table & ~unstable,
            unstable=unstable,
        )

    def observe(self, data: mjx.Data) -> jax.Array:
        """The 20-D state observation of the paper, in its order."""
        ids = self.ids
        ee_pos = data.site_xpos[ids.grasp_site]
        ee_euler = iiwa.hand_euler(data.site_xmat[ids.grasp_site])
        opening = jnp.mean(data.qpos[ids.finger_qpos]) / iiwa.FINGER_TRAVEL * iiwa.OPENING_MAX
        force = jnp.sum(data.sensordata[ids.pad_sensor])
        parts = [ee_pos, ee_euler, opening[None], force[None]]
        for i in range(2):
            parts.append(data.xpos[ids.object_body[i]])
            parts.append(iiwa.mat_to_euler(data.xmat[ids.object_body[i]]))
        return jnp.concatenate(parts).astype(jnp.float32)
