"""The 20-D state observation (SPEC §1 order) and the 5-D action, named once.

Envs write the observation in this order; controllers, HER, the networks' input features, the
image actor's proprioception and the rollout printout read it by these names. No jax here.
"""

OBS_DIM = 20
ACT_DIM = 5  # dx, dy, dz of the grasp point, d yaw, d opening (each in [-1, 1])

EE_POS = slice(0, 3)  # grasp point (between the fingertips) position, m
EE_RPY = slice(3, 6)  # hand roll, pitch, yaw, rad
EE_YAW = 5
OPENING = 6  # gripper opening
FORCE = 7  # total normal force on the finger pads, N
PROPRIO = slice(0, 8)  # the hand's own state: pose, opening, force (the image actor's input)
OBJ0_POS = slice(8, 11)  # object 0 (the one moved: green) position, m
OBJ0_RPY = slice(11, 14)
OBJ0_YAW = 13
OBJ1_POS = slice(14, 17)  # object 1 (the target: purple cube or blue cup) position, m
OBJ1_RPY = slice(17, 20)
OBJ1_YAW = 19


def one(index: int) -> slice:
    """The slice of the entry at `index`: indexing with it keeps a trailing axis of 1."""
    return slice(index, index + 1)
