"""Cup-cup: the small green cup into the big blue one; neither may tip over."""

import jax

from ddpgwb_jax.envs.core import TaskSpec
from ddpgwb_jax.tasks.common import CUP_Z, Task, either_cup_tipped, in_upright_cup


def success(obj_pos: jax.Array, obj_xmat: jax.Array) -> jax.Array:
    """Small cup within 1 cm (xy) of the big one, below its centre + 8 cm, big cup upright."""
    return in_upright_cup(obj_pos, obj_xmat, 0.08)


TASK = Task(
    env=TaskSpec("cup_cup.xml", (CUP_Z, CUP_Z), 0.12, success, either_cup_tipped),
    reference_heights=(0.28, 0.35),
    precise=dict(grasp_dz=0.0, hover_dz=0.08, carry_z=0.33, release_dz=0.16, rest_z=0.075,
                 place_tol=0.01, release_tol=0.003),
    her_goal=(0.0, 0.0, 0.015),  # inside the big cup
)
