"""The reference implementation's base controllers (SPEC §2) as one pure law of the 20-D state.

The law is proportional, stateless and has a single gate, so it keeps working when exploration
noise is added to its actions (as the reference training loop does):

* not holding (finger force below `hold_force`): steer the grasp point over object 0 and down to
  the grasp height, all at once (no xy gate before descending, unless `align_first`); turn the
  hand to the object's yaw; close once below the grasp height. The default never reopens while
  reaching; Base 0 / Base 1 open while above the grasp height and below `reopen_below`.
* holding: steer object 0 over object 1 at the carry height, turned to object 1's yaw, fingers
  kept closing. Within `place_tol` (xy) lower object 0's centre toward `lower_z` and open once it
  is below `open_below` (Base 0: open at once, from the carry height).

Every number is a field of `ReferenceParams`, so the parameters can be passed traced into one
compiled function. Heights are in our frame: the reference's hand heights are mapped once, by
`envs.iiwa.ref_height`, where the tables below are built.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ddpgwb_jax.controllers.core import wrap_quarter_turn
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


class ReferenceParams(NamedTuple):
    """Numbers of one controller of the reference law (m, rad; heights above the table top)."""

    reach_dz: float  # grasp point above object 0's centre to grasp at (the reference's z1)
    carry_z: float  # object 0's centre height while carrying (the reference's z3)
    reach_dx: float = 0.0  # grasp-point aim minus object 0's x while reaching
    reach_dy: float = 0.0  # same for y
    align_first: float = 0.0  # 1: no descent until the x and y errors are each < align_tol
    align_tol: float = 0.05
    # "below the grasp height" counts from this much above it: the reference's arm (position
    # servos, no gravity compensation) settles a little below its target, so its hand crosses
    # the grasp height it steers to; ours settles on the target and would only approach it
    close_tol: float = 0.005
    reopen_below: float = -1.0  # while reaching, open between the grasp height and this height
    place_tol: float = 0.02  # xy distance of object 0 to object 1 that opens the gate
    lower_z: float = 0.15  # inside the gate: object 0's centre goes toward this height
    open_below: float = 0.2  # inside the gate: open once object 0's centre is below this
    open_to: float = 0.2  # the opening that "open" steers to
    drop_at_gate: float = 0.0  # 1: inside the gate open at once and stay at the carry height
    lift_first: float = 0.0  # 1: far from object 1 and low, lift straight up before moving
    lift_tol: float = 0.05  # "far": xy distance above this
    lift_below: float = 0.25  # "low": object 0's centre below this
    kp_pos: float = 5.0
    kp_yaw: float = 2.0
    kp_grip: float = 2.0
    hold_force: float = 1.0  # finger force (N) from which the object counts as held


def reference_action(obs: jax.Array, params: ReferenceParams) -> jax.Array:
    """Base-controller action for one observation.

    Args:
      obs: [20] state observation.
      params: the controller's numbers.

    Returns:
      [5] action in (-1, 1).
    """
    p = params
    ee, f = obs[EE_POS], obs[OPENING]
    obj0, obj1 = obs[OBJ0_POS], obs[OBJ1_POS]
    held = obs[FORCE] >= p.hold_force

    def close_law():
        return jnp.tanh(p.kp_grip * (0.0 - f))

    def open_law():
        return jnp.tanh(p.kp_grip * (p.open_to - f))

    # not holding: over object 0 and down to it, closing once low enough
    reach_err = obj0[:2] + jnp.stack([p.reach_dx, p.reach_dy]) - ee[:2]
    grasp_z = obj0[2] + p.reach_dz
    aligned = jnp.all(jnp.abs(reach_err) < p.align_tol)
    descend = jnp.where((p.align_first > 0.5) & ~aligned, 0.0, 1.0)
    reach_a = jnp.concatenate([jnp.tanh(p.kp_pos * reach_err),
                               (descend * jnp.tanh(p.kp_pos * (grasp_z - ee[2])))[None]])
    low = ee[2] < grasp_z + p.close_tol
    reopen = ~low & (ee[2] < p.reopen_below)
    reach_grip = jnp.where(low, close_law(), jnp.where(reopen, open_law(), 0.0))
    reach_yaw = wrap_quarter_turn(obs[OBJ0_YAW] - obs[EE_YAW])

    # holding: object 0 over object 1 at the carry height; one gate lowers it and lets go
    place_err = obj1[:2] - obj0[:2]
    dist = jnp.linalg.norm(place_err)
    near = dist < p.place_tol
    drop = p.drop_at_gate > 0.5
    lift = (p.lift_first > 0.5) & (dist > p.lift_tol) & (obj0[2] < p.lift_below)
    carry_xy = jnp.where(lift, 0.0, jnp.tanh(p.kp_pos * place_err))
    goal_z = jnp.where(near & ~drop, p.lower_z, p.carry_z)
    carry_a = jnp.concatenate([carry_xy, jnp.tanh(p.kp_pos * (goal_z - obj0[2]))[None]])
    release = near & (drop | (obj0[2] < p.open_below))
    carry_grip = jnp.where(release, open_law(), close_law())
    carry_yaw = wrap_quarter_turn(obs[OBJ1_YAW] - obs[EE_YAW])

    xyz = jnp.where(held, carry_a, reach_a)
    yaw = jnp.tanh(p.kp_yaw * jnp.where(held, carry_yaw, reach_yaw))
    grip = jnp.where(held, carry_grip, reach_grip)
    return jnp.concatenate([xyz, yaw[None], grip[None]])
