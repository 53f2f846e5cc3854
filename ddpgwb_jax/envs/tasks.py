"""The three tasks of the paper: scenes, start spacing, and success / failure predicates.

Predicates follow the reference task code: object 0 (green) is moved onto or into object 1.
Cup lean is measured as the tilt of the cup's z axis, which bounds both roll and pitch.
"""

import jax
import jax.numpy as jnp

from ddpgwb_jax.envs import iiwa
from ddpgwb_jax.envs.core import TaskSpec


def _xy_dist(obj_pos: jax.Array) -> jax.Array:
    return jnp.linalg.norm(obj_pos[0, :2] - obj_pos[1, :2])


def stacking_success(obj_pos: jax.Array, obj_xmat: jax.Array) -> jax.Array:
    """Green cube centred (< 2 cm in xy) on the purple one and resting on it (z < 0.076)."""
    del obj_xmat
    return (_xy_dist(obj_pos) < 0.02) & (obj_pos[0, 2] < 0.076) & (obj_pos[0, 2] > 0.04)


def block_cup_success(obj_pos: jax.Array, obj_xmat: jax.Array) -> jax.Array:
    """Cube within 1 cm (xy) of the cup's axis, below cup centre + 5 cm, cup upright (< 0.2)."""
    return (
        (_xy_dist(obj_pos) < 0.01)
        & (obj_pos[0, 2] - obj_pos[1, 2] < 0.05)
        & (iiwa.tilt(obj_xmat[1]) < 0.2)
    )


def cup_cup_success(obj_pos: jax.Array, obj_xmat: jax.Array) -> jax.Array:
    """Small cup within 1 cm (xy) of the big one, below its centre + 8 cm, big cup upright."""
    return (
        (_xy_dist(obj_pos) < 0.01)
        & (obj_pos[0, 2] - obj_pos[1, 2] < 0.08)
        & (iiwa.tilt(obj_xmat[1]) < 0.2)
    )


def never(obj_pos: jax.Array, obj_xmat: jax.Array) -> jax.Array:
    """Stacking has no irrecoverable failure that ends the episode."""
    del obj_xmat
    return jnp.zeros((), bool)


def cup_tipped(obj_pos: jax.Array, obj_xmat: jax.Array) -> jax.Array:
    """The (blue) cup leans more than 1 rad."""
    del obj_pos
    return iiwa.tilt(obj_xmat[1]) > 1.0


def either_cup_tipped(obj_pos: jax.Array, obj_xmat: jax.Array) -> jax.Array:
    """Either cup leans more than 1 rad."""
    del obj_pos
    return (iiwa.tilt(obj_xmat[0]) > 1.0) | (iiwa.tilt(obj_xmat[1]) > 1.0)


CUBE_Z = 0.025
CUP_Z = 0.075

STACKING = TaskSpec("stacking.xml", (CUBE_Z, CUBE_Z), 0.08, stacking_success, never)
BLOCK_CUP = TaskSpec("block_cup.xml", (CUBE_Z, CUP_Z), 0.11, block_cup_success, cup_tipped)
CUP_CUP = TaskSpec("cup_cup.xml", (CUP_Z, CUP_Z), 0.12, cup_cup_success, either_cup_tipped)
