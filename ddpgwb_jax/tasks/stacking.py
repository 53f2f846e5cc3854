"""Stacking: the green cube onto the purple one."""

import jax

from ddpgwb_jax.envs.core import TaskSpec
from ddpgwb_jax.tasks.common import CUBE_Z, Task, never, xy_dist


def success(obj_pos: jax.Array, obj_xmat: jax.Array) -> jax.Array:
    """Green cube centred (< 2 cm in xy) on the purple one and resting on it (z < 0.076)."""
    del obj_xmat
    return (xy_dist(obj_pos) < 0.02) & (obj_pos[0, 2] < 0.076) & (obj_pos[0, 2] > 0.04)


TASK = Task(
    env=TaskSpec("stacking.xml", (CUBE_Z, CUBE_Z), 0.08, success, never),
    reference_heights=(0.24, 0.10),
    precise=dict(grasp_dz=0.0, hover_dz=0.10, carry_z=0.10, release_dz=0.055),
    her_goal=(0.0, 0.0, 0.05),  # on top of the purple cube
)
