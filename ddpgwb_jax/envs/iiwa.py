"""The KUKA iiwa 14 with its parallel gripper: names, limits, IK and pose helpers.

Everything here is either a constant, a host-side lookup done once when an env is built, or a
pure function of MJX arrays (`ik_step`, `quat_to_euler`, `tilt`).
"""

from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ddpgwb_jax._mjx import mjx
from ddpgwb_jax.names import check_pad_gap

ASSETS_DIR = Path(__file__).resolve().parents[2] / "assets"
SCENES_DIR = ASSETS_DIR / "scenes"

ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("finger_left", "finger_right")
GRASP_SITE = "grasp"
HAND_BODY = "hand"
PAD_SENSORS = ("pad_left", "pad_right")
OBJECT_JOINTS = ("object0", "object1")

# Finger travel per side (m) and the reference task's opening range (rad): opening o in [0, 0.4]
# maps linearly onto a slide target of o / 0.4 * FINGER_TRAVEL per finger, so the pads stand
# 0.3 o m apart: the reference controllers' release opening 0.2 leaves 6 cm between them, clear
# of the 5 cm cube and green cup they let go of (see `controllers.reference`).
FINGER_TRAVEL = 0.06
OPENING_MAX = 0.4
# The reference's frame and ours (SPEC §1, §2): the one place the mapping is written down.
# The reference observes its hand at the last arm link's origin, 0.25-0.28 m above its
# fingertips with the hand pointing down (SPEC §1); we take the middle, 0.265 m. Ours observes
# the grasp point between the pads, whose lower edges (the fingertips) are 0.02 m below it. So
# the reference's hand at height h has its fingertips where ours are with the grasp point at
# h - REF_HAND_ABOVE_EE: its "hand z1 above the object" becomes z1 - 0.245 (a cube is taken
# with the pads centred on it, the fingertips at the table, as the reference's fingers reach
# it), and its z clamp [0.25, 0.65] and start height 0.6 become [0.005, 0.405] and 0.355.
# The clamp's floor is raised to GRASP_FLOOR: the reference's fingers are stopped by the table
# there; ours do not collide with it (only the pads collide, and only with the objects).
REF_HAND_ABOVE_EE = 0.245
GRASP_FLOOR = 0.02  # lowest grasp-point target: the fingertips on the table top
# The reference's hand, to straddle an object of yaw theta with its fingers, aims at the object
# plus 0.02 m along theta + pi/2 plus a fixed (0.02, -0.01) m (its hand link is not centred
# between its fingers). Ours is: its grasp point aims at the object itself. A controller of the
# reference that leaves out the fixed part (Base 0 / Base 1) puts our grasp point at the object
# minus that part.
REF_HAND_XY_OFFSET = (0.02, -0.01)

# Width of every object the tasks grasp (the cubes, the green cup's outside), m.
GRASPED_WIDTH = 0.05


def widen_pads(model: mujoco.MjModel, gap: float) -> mujoco.MjModel:
    """Moves each finger pad (and its touch site) gap / 2 outward, in place; returns `model`.

    The pads then stand `gap` m apart when the fingers are closed (opening 0) and 0.3 o + gap
    at opening o, so a 5 cm object is held at a smaller opening. The reference's fingertips do
    not meet when its fingers are closed (their links stand 4 cm apart at angle 0; where their
    faces stand is not known). The finger servo pulls toward its target 0 with a force in
    proportion to the finger's travel, so its gain is raised by the ratio of the travels at a
    5 cm object (before and after) to keep that object's squeeze at 20 N; the finger travel,
    the force limit and the observed opening are unchanged.

    Raises:
      ValueError: unless 0 <= gap <= names.PAD_GAP_MAX.
    """
    if check_pad_gap(gap) == 0.0:
        return model
    for side, sign in (("left", 1.0), ("right", -1.0)):
        model.geom_pos[model.geom(f"pad_{side}").id, 1] += sign * gap / 2
        model.site_pos[model.site(f"pad_{side}").id, 1] += sign * gap / 2
    a = model.actuator("gripper").id
    travel = GRASPED_WIDTH / 2  # each finger's travel at a 5 cm object, pads touching at 0
    ratio = travel / (travel - gap / 2)
    model.actuator_gainprm[a, 0] *= ratio
    model.actuator_biasprm[a, 1] *= ratio
    return model


def ref_height(h: float) -> float:
    """Our grasp-point height (m) for the reference's hand height `h`."""
    return round(h - REF_HAND_ABOVE_EE, 6)


# A comfortable elbow-up posture that the IK null space is pulled towards.
REST_POSTURE = np.array([0.0, 0.55, 0.0, -1.45, 0.0, 1.15, 0.0])


class RobotIds(NamedTuple):
    """Static indices into MJX arrays, looked up once on the host."""

    arm_qpos: np.ndarray  # [7] qpos addresses of the arm joints
    arm_dof: np.ndarray  # [7] dof addresses of the arm joints
    finger_qpos: np.ndarray  # [2]
    object_qpos: np.ndarray  # [2] start of each object's 7-D free-joint qpos
    object_dof: np.ndarray  # [2] start of each object's 6-D free-joint qvel
    object_body: np.ndarray  # [2] body ids
    grasp_site: int
    hand_body: int
    pad_sensor: np.ndarray  # [2] sensordata addresses of the pad touch sensors


def robot_ids(model: mujoco.MjModel) -> RobotIds:
    """Looks up the static indices of a task scene."""

    def jnt(name):
        return model.joint(name)

    return RobotIds(
        arm_qpos=np.array([jnt(n).qposadr[0] for n in ARM_JOINTS]),
        arm_dof=np.array([jnt(n).dofadr[0] for n in ARM_JOINTS]),
        finger_qpos=np.array([jnt(n).qposadr[0] for n in FINGER_JOINTS]),
        object_qpos=np.array([jnt(n).qposadr[0] for n in OBJECT_JOINTS]),
        object_dof=np.array([jnt(n).dofadr[0] for n in OBJECT_JOINTS]),
        object_body=np.array([model.body(n).id for n in OBJECT_JOINTS]),
        grasp_site=model.site(GRASP_SITE).id,
        hand_body=model.body(HAND_BODY).id,
        pad_sensor=np.array([model.sensor(n).adr[0] for n in PAD_SENSORS]),
    )


def down_rotation(yaw: jax.Array) -> jax.Array:
    """Rotation matrix of a hand pointing straight down, turned by `yaw` about the world z.

    Yaw 0 is the hand of the stretched arm pitched down (a half turn about y), so the home
    posture needs no wrist twist.

    Args:
      yaw: [] yaw angle in radians.

    Returns:
      [3, 3] rotation whose columns are the hand's x, y, z axes in world coordinates.
    """
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    zero = jnp.zeros_like(c)
    x = jnp.stack([-c, -s, zero])
    y = jnp.stack([-s, c, zero])
    z = jnp.stack([zero, zero, -jnp.ones_like(c)])
    return jnp.stack([x, y, z], axis=1)


def hand_euler(xmat: jax.Array) -> jax.Array:
    """Roll, pitch, yaw of the hand relative to "pointing down, yaw 0": (0, 0, yaw) when down.

    Reporting the hand relative to its working orientation keeps the angles away from the
    +-pi wrap that raw Euler angles of a downward hand sit on.
    """
    rel = xmat.reshape(3, 3) @ down_rotation(jnp.zeros(())).T
    return mat_to_euler(rel.reshape(9))


def ik_step(
    m: mjx.Model,
    d: mjx.Data,
    ids: RobotIds,
    target_pos: jax.Array,
    target_yaw: jax.Array,
    max_dq: float,
    damping: float = 0.02,
    null_gain: float = 0.02,
) -> jax.Array:
    """One damped-least-squares IK step from the arm's current joints towards a grasp pose.

    Uses the MJX Jacobian of the grasp site; the 7th degree of freedom is pulled towards
    `REST_POSTURE` in the Jacobian's null space so the elbow does not wander.

    Args:
      m: MJX model.
      d: MJX data whose kinematics (`site_xpos`, `cdof`, ...) are current.
      ids: static indices.
      target_pos: [3] desired grasp-site position.
      target_yaw: [] desired hand yaw (hand pointing down).
      max_dq: largest change of the joint targets per call, relative to the previous targets
        in `d.ctrl` (joint speed limit x control substep).
      damping: DLS damping (m, rad).
      null_gain: gain of the null-space pull towards the rest posture.

    Returns:
      [7] joint position targets for the arm servos.
    """
    q = d.qpos[ids.arm_qpos]
    pos = d.site_xpos[ids.grasp_site]
    rot = d.site_xmat[ids.grasp_site].reshape(3, 3)
    rot_des = down_rotation(target_yaw)
    err_rot = 0.5 * jnp.sum(jnp.cross(rot.T, rot_des.T), axis=0)
    err = jnp.concatenate([target_pos - pos, err_rot])
    jacp, jacr = mjx.jac(m, d, pos, ids.hand_body)
    jac = jnp.concatenate([jacp[ids.arm_dof].T, jacr[ids.arm_dof].T])  # [6, 7]
    jjt = jac @ jac.T + damping**2 * jnp.eye(6)
    jac_pinv = jac.T @ jnp.linalg.solve(jjt, jnp.eye(6))  # [7, 6]
    null = jnp.eye(7) - jac_pinv @ jac
    dq = jac_pinv @ err + null @ (null_gain * (jnp.asarray(REST_POSTURE) - q))
    q_prev = d.ctrl[: q.shape[0]]
    return jnp.clip(q + dq, q_prev - max_dq, q_prev + max_dq)


def quat_to_euler(quat: jax.Array) -> jax.Array:
    """Roll, pitch, yaw (x-y-z extrinsic, as PyBullet reports them) of a unit quaternion.

    Args:
      quat: [4] quaternion (w, x, y, z).

    Returns:
      [3] roll, pitch, yaw in radians.
    """
    w, x, y, z = quat
    roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return jnp.stack([roll, pitch, yaw])


def mat_to_euler(mat: jax.Array) -> jax.Array:
    """Roll, pitch, yaw of a [9] row-major rotation matrix (same convention as quat_to_euler)."""
    r = mat.reshape(3, 3)
    roll = jnp.arctan2(r[2, 1], r[2, 2])
    pitch = jnp.arcsin(jnp.clip(-r[2, 0], -1.0, 1.0))
    yaw = jnp.arctan2(r[1, 0], r[0, 0])
    return jnp.stack([roll, pitch, yaw])


def tilt(xmat: jax.Array) -> jax.Array:
    """Angle (rad) between a body's z axis and the world's: how far a cup leans, any direction."""
    return jnp.arccos(jnp.clip(xmat.reshape(3, 3)[2, 2], -1.0, 1.0))


def solve_home_qpos(model: mujoco.MjModel, ids: RobotIds, pos, yaw: float = 0.0) -> np.ndarray:
    """Arm joints that put the grasp site at `pos`, hand down, found with MuJoCo C on the host.

    Args:
      model: the task's MuJoCo model.
      ids: static indices.
      pos: [3] grasp-site position.
      yaw: hand yaw.

    Returns:
      [7] joint angles.
    """
    data = mujoco.MjData(model)
    q = REST_POSTURE.copy()
    rot_des = np.array(down_rotation(jnp.float32(yaw)), dtype=np.float64)
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for _ in range(200):
        data.qpos[ids.arm_qpos] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        rot = data.site_xmat[ids.grasp_site].reshape(3, 3)
        err = np.concatenate(
            [np.asarray(pos) - data.site_xpos[ids.grasp_site],
             0.5 * np.sum(np.cross(rot.T, rot_des.T), axis=0)]
        )
        mujoco.mj_jacSite(model, data, jacp, jacr, ids.grasp_site)
        jac = np.concatenate([jacp[:, ids.arm_dof], jacr[:, ids.arm_dof]])
        pinv = jac.T @ np.linalg.inv(jac @ jac.T + 1e-4 * np.eye(6))
        q = q + pinv @ err + (np.eye(7) - pinv @ jac) @ (0.1 * (REST_POSTURE - q))
    return q
