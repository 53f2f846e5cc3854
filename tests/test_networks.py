"""Actor and critic shapes and output ranges (SPEC §3)."""

import jax
import jax.numpy as jnp
import pytest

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


@pytest.mark.slow
def test_bfloat16_hidden_layers_share_the_float32_parameters_and_stay_close():
    obs = jax.random.normal(jax.random.key(2), (64, 20))
    act = jnp.tanh(jax.random.normal(jax.random.key(3), (64, 5)))
    pa = Actor().init(jax.random.key(0), obs)
    pc = Critic().init(jax.random.key(1), obs, act)
    for net, params, args in ((Actor, pa, (obs,)), (Critic, pc, (obs, act))):
        low = net(dtype="bfloat16")
        mine = low.init(jax.random.key(0 if net is Actor else 1), *args)
        assert jax.tree.structure(mine) == jax.tree.structure(params)
        assert all(p.dtype == jnp.float32 for p in jax.tree.leaves(mine))
        full, half = net().apply(params, *args), low.apply(params, *args)
        assert half.dtype == jnp.float32
        # bfloat16 keeps 8 bits of mantissa: differences of ~1e-3, never of the outputs' scale
        assert 0 < float(jnp.abs(full - half).max()) < 0.02
        grads = jax.grad(lambda p, low=low, args=args: low.apply(p, *args).sum())(params)
        assert all(g.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(g)))
                   for g in jax.tree.leaves(grads))
