"""Actor and critic shapes and output ranges (SPEC §3)."""

import jax
import jax.numpy as jnp

from ddpgwb_jax.agent.networks import Actor, Critic


def test_shapes_and_ranges():
    obs, act = jnp.ones((7, 20)) * 3.0, jnp.ones((7, 5))
    actor, critic = Actor(), Critic()
    pa = actor.init(jax.random.key(0), obs)
    pc = critic.init(jax.random.key(1), obs, act)
    a, q = actor.apply(pa, obs), critic.apply(pc, obs, act)
    assert a.shape == (7, 5) and q.shape == (7,)
    assert bool(jnp.all(jnp.abs(a) < 1)) and bool(jnp.all((q > 0) & (q < 1)))
    sizes = [p.shape for p in jax.tree.leaves(pa)]
    assert sorted(sizes) == sorted([(256,), (20, 256), (256,), (256, 256), (5,), (256, 5)])
    assert sorted(p.shape for p in jax.tree.leaves(pc)) == sorted(
        [(256,), (25, 256), (256,), (256, 256), (1,), (256, 1)])
