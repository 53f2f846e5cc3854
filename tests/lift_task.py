"""A task added from outside the package: lift the green cube 10 cm (the stacking scene).

`tests/test_registration.py` registers it; README's "Adding a task" shows the same module.
"""

from ddpgwb_jax.envs.core import TaskSpec
from ddpgwb_jax.tasks.common import CUBE_Z, Task, never


def lifted(obj_pos, obj_xmat):
    """The green cube's centre 10 cm above its resting height."""
    del obj_xmat
    return obj_pos[0, 2] > CUBE_Z + 0.10


TASK = Task(
    env=TaskSpec("stacking.xml", (CUBE_Z, CUBE_Z), 0.08, lifted, never),
    reference_heights=(0.24, 0.20),  # the reference controller's reach and carry heights
    precise=dict(grasp_dz=0.0, hover_dz=0.10, carry_z=0.20, release_dz=0.3),
    her_goal=(0.0, 0.0, 0.10),
)
