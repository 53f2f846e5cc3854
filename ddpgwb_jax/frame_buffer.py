"""A replay buffer for image policies that stores every frame once, as uint8.

The trainer adds blocks of `num_envs` transitions per env step, in step order, so the transition
after slot i of the same env sits at slot i + num_envs. Each slot stores the frames of its
observation s_t; the frames of s_{t+1} are then those of the next slot, or, for the newest block,
the envs' current frames (`head`). Where the episode ended at s_{t+1} the next slot holds the
next episode's first frame instead: after a termination no bootstrap reads s_{t+1}'s frames, and
after a truncation (time limit) they come from a second, small ring of "last frames" that `add`
fills from the items' `next_frames` of the truncated rows only; each such transition keeps its
slot there (`next_slot`). With episodes of `episode_length` steps that ring needs
capacity // episode_length + num_envs slots (1% of the buffer at 100 steps): no live
transition's last frame is overwritten.

Memory per transition: the frames (views x H x W x 3 bytes, 98,304 at 2 x 128 x 128, plus 1% for
the last frames) and the state transition (~300 bytes, with the qpos of its frames, from which
a resumed run renders them again: `ddpgwb_jax.render.pose_renderers`).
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

    replay: ReplayState  # Transition with frames and next_slot (next_frames is None)
    head: jax.Array  # uint8 [num_envs, views, H, W, 3]: frames of the envs' current obs
    last: jax.Array  # uint8 [last_capacity, views, H, W, 3]: s_{t+1} frames of truncations
    last_ptr: jax.Array  # int32: the next slot of `last` to write
    last_qpos: jax.Array  # float32 [last_capacity, nq]: the qpos each `last` frame shows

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


def last_capacity_for(capacity: int, num_envs: int, episode_length: int) -> int:
    """Slots of the last-frame ring that episodes of `episode_length` steps need.

    A live transition is at most capacity // num_envs env steps old; since it was added each
    env has truncated at most once per `episode_length` steps, and once more at the window's
    edge.
    """
    return capacity // episode_length + num_envs


def make_frame_buffer(capacity: int, batch_size: int, num_envs: int,
                      last_capacity: int) -> FrameBuffer:
    """Builds the frame buffer.

    Args:
      capacity: transitions per seed; rounded down to a multiple of num_envs.
      batch_size: transitions per sample.
      num_envs: envs whose transitions every `add` appends, one block per env step.
      last_capacity: slots for the s_{t+1} frames of truncated transitions; at least the
        truncations among the last `capacity` transitions (`last_capacity_for`).

    Returns:
      FrameBuffer(init, add, sample, can_sample, capacity); `add(state, items, head)` takes
      items [k * num_envs, ...] in step-major order, with the frames of s_{t+1} as
      `next_frames` (only the truncated rows' are kept), and the envs' frames after the last
      step.
    """
    capacity = capacity // num_envs * num_envs
    if capacity < num_envs:
        raise ValueError(f"capacity {capacity} holds less than one block of {num_envs} envs")
    if last_capacity < 1:
        raise ValueError(f"last_capacity must be positive, got {last_capacity}")
    inner = make_buffer(capacity, batch_size)

    def init(example: Transition) -> FrameReplayState:
        head = jnp.zeros((num_envs, *example.frames.shape), jnp.uint8)
        last = jnp.zeros((last_capacity, *example.frames.shape), jnp.uint8)
        stored = example._replace(next_frames=None, next_qpos=None, next_slot=jnp.int32(0))
        last_qpos = jnp.zeros((last_capacity, *example.qpos.shape), jnp.float32)
        return FrameReplayState(replay=inner.init(stored), head=head, last=last,
                                last_ptr=jnp.int32(0), last_qpos=last_qpos)

    def add(state: FrameReplayState, items: Transition, head: jax.Array) -> FrameReplayState:
        n = items.obs.shape[0]
        if n % num_envs:
            raise ValueError(f"add {n} items: not whole blocks of {num_envs} envs")
        need = items.truncated & ~items.terminated
        order = jnp.cumsum(need) - 1  # the rank of each truncated row, in step order
        slot = (state.last_ptr + order) % last_capacity
        at = jnp.where(need, slot, last_capacity)  # out of range: dropped
        last = state.last.at[at].set(items.next_frames.astype(jnp.uint8), mode="drop")
        last_qpos = state.last_qpos.at[at].set(items.next_qpos.astype(jnp.float32), mode="drop")
        stored = items._replace(next_frames=None, next_qpos=None,
                                next_slot=jnp.where(need, slot, 0))
        return FrameReplayState(replay=inner.add(state.replay, stored),
                                head=head.astype(jnp.uint8), last=last,
                                last_ptr=(state.last_ptr + jnp.sum(need)) % last_capacity,
                                last_qpos=last_qpos)

    def sample(state: FrameReplayState, key: jax.Array) -> Transition:
        replay = state.replay
        idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(replay.size, 1))
        batch = jax.tree.map(lambda buf: buf[idx], replay.data)
        newest = (replay.ptr - 1 - idx) % capacity < num_envs
        frames = replay.data.frames
        next_frames = jnp.where(newest[:, None, None, None, None], state.head[idx % num_envs],
                                frames[(idx + num_envs) % capacity])
        truncated = (batch.truncated & ~batch.terminated)[:, None, None, None, None]
        next_frames = jnp.where(truncated, state.last[batch.next_slot], next_frames)
        return batch._replace(next_frames=next_frames, next_slot=None, qpos=None)

    def can_sample(state: FrameReplayState) -> jax.Array:
        return inner.can_sample(state.replay)

    return FrameBuffer(init=init, add=add, sample=sample, can_sample=can_sample,
                       capacity=capacity)
