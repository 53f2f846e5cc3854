"""What a task module defines, and the predicates the paper's three tasks share.

Predicates follow the reference task code: object 0 (green) is moved onto or into object 1.
Cup lean is measured as the tilt of the cup's z axis, which bounds both roll and pitch.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ddpgwb_jax.envs import iiwa
from ddpgwb_jax.envs.core import TaskSpec

CUBE_Z = 0.025  # resting height of a cube's centre
CUP_Z = 0.075  # resting height of a cup's centre


class Task(NamedTuple):
    """One task: its env part and the numbers its base controllers and HER read."""

    env: TaskSpec  # scene, resting heights, start spacing, success and failure predicates
    # The reference controller's hand height above object 0 while reaching (z1, a reference
    # hand height, mapped into ours by `iiwa.ref_height`) and object 0's carry height (z3)
    reference_heights: tuple[float, float]
    # The gated template controller (`precise`): `controllers.core.TemplateParams` fields
    precise: dict
    her_goal: tuple[float, float, float]  # where object 0 should end, from object 1's centre


def xy_dist(obj_pos: jax.Array) -> jax.Array:
    """Horizontal distance between the two objects' centres."""
    return jnp.linalg.norm(obj_pos[0, :2] - obj_pos[1, :2])


def in_upright_cup(obj_pos: jax.Array, obj_xmat: jax.Array, depth: float) -> jax.Array:
    """Object 0 in the cup: within 1 cm (xy) of its axis, below its centre + `depth`.

    The cup (object 1) must stand upright too (tilt < 0.2 rad).
    """
    return ((xy_dist(obj_pos) < 0.01) & (obj_pos[0, 2] - obj_pos[1, 2] < depth)
            & (iiwa.tilt(obj_xmat[1]) < 0.2))


def never(obj_pos: jax.Array, obj_xmat: jax.Array) -> jax.Array:
    """No irrecoverable failure that ends the episode."""
    del obj_xmat
    return jnp.zeros((), bool)


def cup_tipped(obj_pos: jax.Array, obj_xmat: jax.Array) -> jax.Array:
    """The (blue) cup, object 1, leans more than 1 rad."""
    del obj_pos
    return iiwa.tilt(obj_xmat[1]) > 1.0


def either_cup_tipped(obj_pos: jax.Array, obj_xmat: jax.Array) -> jax.Array:
    """Either cup leans more than 1 rad."""
    del obj_pos
    return (iiwa.tilt(obj_xmat[0]) > 1.0) | (iiwa.tilt(obj_xmat[1]) > 1.0)
