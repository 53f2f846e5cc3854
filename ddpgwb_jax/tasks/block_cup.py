"""Block-cup: the green cube into the blue cup, which must stay upright."""

import jax

from ddpgwb_jax.envs.core import TaskSpec
from ddpgwb_jax.tasks.common import CUBE_Z, CUP_Z, Task, cup_tipped, in_upright_cup


def success(obj_pos: jax.Array, obj_xmat: jax.Array) -> jax.Array:
    """Cube within 1 cm (xy) of the cup's axis, below cup centre + 5 cm, cup upright (< 0.2)."""
    return in_upright_cup(obj_pos, obj_xmat, 0.05)


TASK = Task(
    env=TaskSpec("block_cup.xml", (CUBE_Z, CUP_Z), 0.11, success, cup_tipped),
    reference_heights=(0.24, 0.25),
    precise=dict(grasp_dz=0.0, hover_dz=0.10, carry_z=0.25, release_dz=0.115, place_tol=0.01,
                 release_tol=0.005),
    her_goal=(0.0, 0.0, -0.035),  # on the cup's bottom
)
