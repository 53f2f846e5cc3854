"""The gated template controller (`precise`): the paper's template (Alg. 2), hover and tolerances.

DDPGwB queries the base controller at arbitrary replayed states (paper §III), so a controller
keeps no phase memory: the phase is read off the observation (finger force, opening, poses).

Template (SPEC §2): steer towards a desired pose with a = tanh(Kp (p_desired - p_current)),
Kp 5 for position and 2 for yaw; close the grip once low enough around the object; once the pads
feel the object (finger force), carry it over the target at a carry height, turned square to the
target, descend when within an xy tolerance, and open at the release height.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ddpgwb_jax.obs_layout import (
    EE_POS,
    EE_YAW,
    FORCE,
    OBJ0_POS,
    OBJ0_YAW,
    OBJ1_POS,
    OBJ1_YAW,
    OPENING,
)


class TemplateParams(NamedTuple):
    """Numbers that make one controller of the template (all heights are object centres, m).

    All fields are numbers, so a NamedTuple of them can be passed traced into a jitted function
    and several controllers share one compile.
    """

    grasp_dz: float  # grasp point above object 0's centre when grasping
    hover_dz: float  # grasp point above the grasp height while aligning over object 0
    carry_z: float  # object 0 centre height while carrying
    release_dz: float  # object 0 centre above object 1 centre at which to let go
    rest_z: float = 0.025  # object 0 centre height when resting on the table
    align_tol: float = 0.01  # xy error (m) under which the hand descends onto object 0
    place_tol: float = 0.02  # xy error (m) of object 0 over object 1 under which it descends
    release_tol: float = 0.02  # xy error (m) of object 0 over object 1 under which it lets go
    kp_pos: float = 5.0  # position gain
    kp_yaw: float = 2.0  # yaw gain
    lift_first: float = 0.0  # 1: lift to carry height before moving across (slow, careful)
    hold_force: float = 1.0  # finger force (N) above which the object counts as held


def wrap_quarter_turn(angle: jax.Array) -> jax.Array:
    """Wraps an angle into [-pi/4, pi/4): square objects look the same every quarter turn."""
    return (angle + jnp.pi / 4) % (jnp.pi / 2) - jnp.pi / 4


def template_action(obs: jax.Array, params: TemplateParams) -> jax.Array:
    """Base-controller action for one observation (paper Alg. 2).

    Args:
      obs: [20] state observation.
      params: the task's controller numbers.

    Returns:
      [5] action in (-1, 1).
    """
    p = params
    ee, obj0, obj1 = obs[EE_POS], obs[OBJ0_POS], obs[OBJ1_POS]
    # Held: the pads feel it, or it hangs between the fingers off the table (the touch reading
    # dips while a held object swings, and letting go then would drop it mid-carry).
    in_hand = jnp.linalg.norm(obj0 + jnp.array([0.0, 0.0, p.grasp_dz]) - ee) < 0.02
    lifted = obj0[2] > p.rest_z + 0.01
    held = ((obs[FORCE] > p.hold_force) | (in_hand & lifted)) & (obs[OPENING] > 0.02)

    # REACH: over object 0, yaw to its faces, descend once aligned, close once at grasp height.
    grasp_z = obj0[2] + p.grasp_dz
    reach_err_xy = obj0[:2] - ee[:2]
    aligned = jnp.linalg.norm(reach_err_xy) < p.align_tol
    reach_z = jnp.where(aligned, grasp_z, grasp_z + p.hover_dz)
    reach_goal = jnp.concatenate([obj0[:2], reach_z[None]])
    at_grasp = aligned & (ee[2] < grasp_z + 0.01)
    yaw_err = wrap_quarter_turn(obs[OBJ0_YAW] - obs[EE_YAW])
    reach_grip = jnp.where(at_grasp, -1.0, 1.0)

    # CARRY: object 0 over object 1 at carry height, descend when close, open at release height.
    place_err_xy = obj1[:2] - obj0[:2]
    over = jnp.linalg.norm(place_err_xy) < p.place_tol
    release_z = obj1[2] + p.release_dz
    carry_obj_z = jnp.where(over, release_z, p.carry_z)
    low = obj0[2] < p.carry_z - 0.02
    move_xy = jnp.where((p.lift_first > 0.5) & low & ~over, 0.0, 1.0)
    carry_delta = jnp.concatenate([move_xy * place_err_xy, (carry_obj_z - obj0[2])[None]])
    aimed = jnp.linalg.norm(place_err_xy) < p.release_tol
    release = over & aimed & (obj0[2] < release_z + 0.01)
    carry_grip = jnp.where(release, 1.0, -1.0)

    delta = jnp.where(held, carry_delta, reach_goal - ee)
    grip = jnp.where(held, carry_grip, reach_grip)
    # while carrying, turn the held object square to the target (square objects, square cups)
    carry_yaw_err = wrap_quarter_turn(obs[OBJ1_YAW] - obs[OBJ0_YAW])
    yaw_a = jnp.tanh(p.kp_yaw * jnp.where(held, carry_yaw_err, yaw_err))
    return jnp.concatenate([jnp.tanh(p.kp_pos * delta), yaw_a[None], grip[None]])
