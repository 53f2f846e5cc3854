"""Records shared by the buffer, the losses and the training loop."""

from typing import NamedTuple

import jax


class Transition(NamedTuple):
    """One environment transition (a leading batch axis is added by the callers)."""

    obs: jax.Array  # [obs_dim] s_t
    action: jax.Array  # [act_dim] executed a_t
    reward: jax.Array  # [] r_t
    terminated: jax.Array  # [] bool: s_{t+1} is terminal (no bootstrap)
    truncated: jax.Array  # [] bool: time limit at s_{t+1} (bootstrap)
    next_obs: jax.Array  # [obs_dim] s_{t+1}, the true next state (never a reset state)
    t: jax.Array | None = None  # [] int32 step of s_t in its episode (HER finds futures by it)
    # Image policies only (see ddpgwb_jax.frame_buffer): uint8 [views, H, W, 3] frames of s_t and
    # s_{t+1}, and, in the buffer, the int32 slot of a truncated transition's s_{t+1} frames.
    frames: jax.Array | None = None
    next_frames: jax.Array | None = None
    next_slot: jax.Array | None = None
    # ... and the qpos of s_t and s_{t+1} (float32 [nq]), from which those frames are rendered
    # again after a checkpoint that left them out (`ddpgwb_jax.render.pose_renderers`)
    qpos: jax.Array | None = None
    next_qpos: jax.Array | None = None
