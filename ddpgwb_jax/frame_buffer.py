"""A replay buffer for image policies that stores every frame once, as uint8.

The trainer adds blocks of `num_envs` transitions per env step, in step order, so the transition
after slot i of the same env sits at slot i + num_envs. Each slot stores the frames of its
observation s_t; the frames of s_{t+1} are then those of the next slot, or, for the newest block,
the envs' current frames (`head`). Where the episode ended at s_{t+1} the next slot holds the
next episode's first frame instead: after a termination no bootstrap reads s_{t+1}'s frames, and
after a truncation (time limit) they are rendered at sample time from the stored configuration
`next_qpos` (at most `render_slots` per batch; with 100-step episodes a batch of 256 holds ~2.6
truncations on average, and more than 16 has probability < 1e-8; rows past the limit keep the
next episode's frame).

Memory per transition: the frames (views x H x W x 3 bytes, 98,304 at 2 x 128 x 128) plus the
state transition and next_qpos (~300 bytes).
"""

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from ddpgwb_jax.buffer import ReplayState, make_buffer
from ddpgwb_jax.types import Transition


@struct.dataclass
class FrameReplayState:
    """A replay buffer of transitions with frames, and the frames of each env's current obs."""

    replay: ReplayState  # Transition with frames and next_qpos (next_frames is None)
    head: jax.Array  # uint8 [num_envs, views, H, W, 3]: frames of the envs' current obs

    @property
    def size(self) -> jax.Array:
        """Transitions stored."""
        return self.replay.size


class FrameBuffer(NamedTuple):
    """The pure functions of a frame replay buffer, and its capacity."""

    init: Callable[[Transition], FrameReplayState]
    add: Callable[[FrameReplayState, Transition, jax.Array], FrameReplayState]
    sample: Callable[[FrameReplayState, jax.Array], Transition]
    can_sample: Callable[[FrameReplayState], jax.Array]
    capacity: int


def make_frame_buffer(capacity: int, batch_size: int, num_envs: int,
                      render_qpos: Callable[[jax.Array], jax.Array],
                      render_slots: int = 16) -> FrameBuffer:
    """Builds the frame buffer.

    Args:
      capacity: transitions per seed; rounded down to a multiple of num_envs.
      batch_size: transitions per sample.
      num_envs: envs whose transitions every `add` appends, one block per env step.
      render_qpos: pure `qpos [nq] -> uint8 frames [views, H, W, 3]`.
      render_slots: truncated transitions per batch whose next frames are rendered.

    Returns:
      FrameBuffer(init, add, sample, can_sample, capacity); `add(state, items, head)` takes
      items [k * num_envs, ...] in step-major order and the envs' frames after the last step.
    """
    capacity = capacity // num_envs * num_envs
    if capacity < num_envs:
        raise ValueError(f"capacity {capacity} holds less than one block of {num_envs} envs")
    inner = make_buffer(capacity, batch_size)

    def init(example: Transition) -> FrameReplayState:
        head = jnp.zeros((num_envs, *example.frames.shape), jnp.uint8)
        return FrameReplayState(replay=inner.init(example._replace(next_frames=None)), head=head)

    def add(state: FrameReplayState, items: Transition, head: jax.Array) -> FrameReplayState:
        n = items.obs.shape[0]
        if n % num_envs:
            raise ValueError(f"add {n} items: not whole blocks of {num_envs} envs")
        return FrameReplayState(replay=inner.add(state.replay, items._replace(next_frames=None)),
                                head=head.astype(jnp.uint8))

    def sample(state: FrameReplayState, key: jax.Array) -> Transition:
        replay = state.replay
        idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(replay.size, 1))
        batch = jax.tree.map(lambda buf: buf[idx], replay.data)
        newest = (replay.ptr - 1 - idx) % capacity < num_envs
        frames = replay.data.frames
        next_frames = jnp.where(newest[:, None, None, None, None], state.head[idx % num_envs],
                                frames[(idx + num_envs) % capacity])
        need = batch.truncated & ~batch.terminated
        rows = jnp.nonzero(need, size=render_slots, fill_value=batch_size)[0]
        rendered = jax.vmap(render_qpos)(batch.next_qpos[jnp.minimum(rows, batch_size - 1)])
        next_frames = next_frames.at[rows].set(rendered, mode="drop")
        return batch._replace(next_frames=next_frames)

    def can_sample(state: FrameReplayState) -> jax.Array:
        return inner.can_sample(state.replay)

    return FrameBuffer(init=init, add=add, sample=sample, can_sample=can_sample,
                       capacity=capacity)
