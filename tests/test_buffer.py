"""Device replay buffer: wrap-around, can_sample, uniform sampling of filled slots, seed vmap."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ddpgwb_jax.buffer import make_buffer
from ddpgwb_jax.types import Transition


def _items(start, n):
    x = jnp.arange(start, start + n, dtype=jnp.float32)
    return Transition(obs=x[:, None], action=jnp.stack([x, -x], 1), reward=x,
                      terminated=x > 100, truncated=x < 0, next_obs=x[:, None] + 1)


EXAMPLE = jax.tree.map(lambda x: x[0], _items(0, 1))


def test_bad_sizes_are_rejected_eagerly():
    with pytest.raises(ValueError, match="exceeds capacity"):
        make_buffer(capacity=4, batch_size=2, min_size=5)
    with pytest.raises(ValueError, match="positive"):
        make_buffer(capacity=0, batch_size=2)


def test_wrap_around_keeps_the_newest():
    buf = make_buffer(capacity=5, batch_size=3)
    add = jax.jit(buf.add)
    state = buf.init(EXAMPLE)
    assert not bool(buf.can_sample(state))
    state = add(state, _items(0, 3))
    assert int(state.size) == 3 and int(state.ptr) == 3 and bool(buf.can_sample(state))
    state = add(state, _items(3, 4))  # 7 items in 5 slots: 5 and 6 overwrite 0 and 1
    assert int(state.size) == 5 and int(state.ptr) == 2
    np.testing.assert_array_equal(state.data.reward, [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(state.data.next_obs[:, 0], [6, 7, 3, 4, 5])
    chex.assert_trees_all_equal_dtypes(state.data, buf.init(EXAMPLE).data)


def test_sample_only_filled_slots_and_rows_stay_together():
    buf = make_buffer(capacity=100, batch_size=512, min_size=1)
    state = buf.add(buf.init(EXAMPLE), _items(10, 7))
    batch = jax.jit(buf.sample)(state, jax.random.key(0))
    r = np.asarray(batch.reward)
    assert set(r.tolist()) == set(range(10, 17))  # all filled slots drawn, no empty ones
    np.testing.assert_array_equal(np.asarray(batch.action[:, 0]), r)
    np.testing.assert_array_equal(np.asarray(batch.next_obs[:, 0]), r + 1)


def test_vmap_over_seeds_gives_independent_buffers():
    buf = make_buffer(capacity=4, batch_size=2)
    states = jax.vmap(lambda _: buf.init(EXAMPLE))(jnp.arange(2))
    items = jax.tree.map(lambda a, b: jnp.stack([a, b]), _items(0, 3), _items(50, 3))
    states = jax.vmap(buf.add)(states, items)
    np.testing.assert_array_equal(states.data.reward, [[0, 1, 2, 0], [50, 51, 52, 0]])
    np.testing.assert_array_equal(states.size, [3, 3])
