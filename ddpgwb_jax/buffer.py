"""A replay buffer in device arrays with a pure init/add/sample API (flashbax style).

Capacity is per seed: under `vmap` over seeds every seed has its own buffer and there are no
collectives across the seed axis.
"""

from typing import Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class ReplayState:
    """Ring buffer contents; `data` leaves have a leading [capacity] axis."""

    data: object  # a pytree (e.g. Transition) of [capacity, ...] arrays
    ptr: jax.Array  # [] int32: next slot to write
    size: jax.Array  # [] int32: filled slots, at most capacity


class Buffer(NamedTuple):
    """The buffer's pure functions, bound to one capacity and batch size."""

    init: Callable[[object], ReplayState]
    add: Callable[[ReplayState, object], ReplayState]
    sample: Callable[[ReplayState, jax.Array], object]
    can_sample: Callable[[ReplayState], jax.Array]


def make_buffer(capacity: int, batch_size: int, min_size: int | None = None) -> Buffer:
    """Builds a uniform replay buffer.

    Args:
      capacity: slots per buffer (per seed).
      batch_size: transitions per `sample`.
      min_size: `can_sample` is true from this many stored transitions (default batch_size).

    Returns:
      Buffer(init, add, sample, can_sample), all pure and jit-able.

    Raises:
      ValueError: for non-positive sizes or min_size above capacity.
    """
    min_size = batch_size if min_size is None else min_size
    if capacity < 1 or batch_size < 1 or min_size < 1:
        raise ValueError("capacity, batch_size and min_size must be positive")
    if min_size > capacity:
        raise ValueError(f"min_size {min_size} exceeds capacity {capacity}")

    def init(example) -> ReplayState:
        """Empty buffer shaped after one (unbatched) example item."""
        data = jax.tree.map(lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype),
                            example)
        return ReplayState(data=data, ptr=jnp.int32(0), size=jnp.int32(0))

    def add(state: ReplayState, items) -> ReplayState:
        """Writes a batch of items [n, ...] at the pointer, wrapping past capacity."""
        n = jax.tree.leaves(items)[0].shape[0]
        chex.assert_tree_shape_prefix(items, (n,))
        if n > capacity:
            raise ValueError(f"cannot add {n} items to a buffer of capacity {capacity}")
        idx = (state.ptr + jnp.arange(n)) % capacity
        data = jax.tree.map(lambda buf, x: buf.at[idx].set(x.astype(buf.dtype)), state.data, items)
        return ReplayState(data=data, ptr=(state.ptr + n) % capacity,
                           size=jnp.minimum(state.size + n, capacity))

    def sample(state: ReplayState, key: jax.Array):
        """Uniform batch [batch_size, ...] from the filled slots."""
        idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
        return jax.tree.map(lambda buf: buf[idx], state.data)

    def can_sample(state: ReplayState) -> jax.Array:
        return state.size >= min_size

    return Buffer(init=init, add=add, sample=sample, can_sample=can_sample)
