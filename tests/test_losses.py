"""DDPGwB losses against hand-computed numbers, under jit and without it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ddpgwb_jax.agent.losses import actor_loss, bootstrap_target, critic_loss


@pytest.fixture(params=[jax.jit, lambda f: f], ids=["jit", "nojit"])
def variant(request):
    return request.param


def test_target_takes_the_max_over_actor_and_base_actions(variant):
    fn = variant(bootstrap_target)
    y = fn(jnp.float32(0.0), jnp.bool_(False), jnp.float32(0.3), jnp.array([0.5, 0.7]), 0.9)
    assert float(y) == pytest.approx(0.9 * 0.7)
    y = fn(jnp.float32(0.0), jnp.bool_(False), jnp.float32(0.8), jnp.array([0.5, 0.7]), 0.9)
    assert float(y) == pytest.approx(0.9 * 0.8)  # the actor wins
    plain = variant(lambda *a: bootstrap_target(*a, base_bootstrap=False))  # a static switch
    y = plain(jnp.float32(0.0), jnp.bool_(False), jnp.float32(0.3), jnp.array([0.5, 0.7]), 0.9)
    assert float(y) == pytest.approx(0.9 * 0.3)  # plain DDPG target


def test_no_bootstrap_through_termination(variant):
    fn = variant(bootstrap_target)
    y = fn(jnp.float32(1.0), jnp.bool_(True), jnp.float32(0.9), jnp.array([0.95]), 0.99)
    assert float(y) == pytest.approx(1.0)
    # batched with vmap: terminated rows keep only the reward
    y = jax.vmap(bootstrap_target, in_axes=(0, 0, 0, 0, None))(
        jnp.array([0.0, 1.0]), jnp.array([False, True]), jnp.array([0.5, 0.5]),
        jnp.array([[0.2], [0.2]]), 0.5)
    np.testing.assert_allclose(y, [0.25, 1.0])


def test_critic_loss_is_mean_squared_error(variant):
    loss = variant(critic_loss)(jnp.array([0.5, 0.2]), jnp.array([1.0, 0.0]))
    assert float(loss) == pytest.approx((0.25 + 0.04) / 2)


def test_actor_loss_q_filter_mask_and_lambda(variant):
    a_actor = jnp.array([[0.0, 0.0], [0.5, 0.5], [1.0, 0.0]])
    q_actor = jnp.array([0.2, 0.9, 0.4])
    a_base = jnp.array([[[1.0, 0.0], [0.0, 1.0]],  # row 0: base 1 (q 0.6) beats the actor
                        [[0.0, 0.0], [0.0, 0.0]],  # row 1: the actor (0.9) beats both
                        [[0.0, -1.0], [0.0, 1.0]]])  # row 2: base 0 (q 0.5) beats 0.4
    q_base = jnp.array([[0.3, 0.6], [0.1, 0.2], [0.5, 0.45]])
    loss, m = variant(lambda *a: actor_loss(*a, bc_lambda=0.02))(a_actor, q_actor, a_base, q_base)
    # masked rows 0 and 2, each the mean over its 2 action dimensions:
    # ((0-0)^2 + (0-1)^2) / 2 = 0.5 and ((1-0)^2 + (0+1)^2) / 2 = 1 -> (0.5 + 1) / 2 rows
    bc = (0.5 + 1.0) / 2.0
    assert float(m["bc_loss"]) == pytest.approx(bc)
    assert float(m["bc_mask"]) == pytest.approx(2 / 3)
    assert float(loss) == pytest.approx(bc - 0.02 * np.mean([0.2, 0.9, 0.4]))
    loss_off, m_off = actor_loss(a_actor, q_actor, a_base, q_base, 0.02, bc_filter=False)
    assert float(m_off["bc_loss"]) == 0.0
    assert float(loss_off) == pytest.approx(-0.02 * 0.5)


def test_actor_loss_with_empty_mask_divides_by_one():
    loss, m = actor_loss(jnp.zeros((2, 1)), jnp.array([0.9, 0.9]), jnp.ones((2, 1, 1)),
                         jnp.array([[0.1], [0.2]]), 1.0)
    assert float(m["bc_loss"]) == 0.0 and float(loss) == pytest.approx(-0.9)


def test_bc_term_is_the_mean_over_action_dimensions():
    # one masked row, 5 action dimensions, each 0.2 off: mean 0.04 (a sum would give 0.2)
    a_base = jnp.full((1, 1, 5), 0.2)
    loss, m = actor_loss(jnp.zeros((1, 5)), jnp.array([0.1]), a_base, jnp.array([[0.5]]), 0.0)
    assert float(m["bc_loss"]) == pytest.approx(0.04) and float(loss) == pytest.approx(0.04)


def test_actor_gradient_reaches_the_actor_only_through_bc_and_q():
    a_base = jnp.array([[[1.0]]])
    q_base = jnp.array([[0.9]])

    def f(a):
        return actor_loss(a, jnp.sum(a, axis=-1) * 0.1, a_base, q_base, 0.5)[0]

    g = jax.grad(f)(jnp.array([[0.0]]))
    # d/da [(a - 1)^2] - 0.5 * 0.1 = -2 - 0.05
    np.testing.assert_allclose(g, [[-2.05]], rtol=1e-6)


def test_action_l2_weighs_the_mean_squared_action_against_the_mean_q():
    a_actor = jnp.array([[0.5, -0.5], [0.0, 1.0]])  # mean square (0.25 + 0.25 + 0 + 1) / 4
    q_actor = jnp.array([0.2, 0.4])
    a_base = jnp.zeros((2, 1, 2))
    q_base = jnp.array([[0.0], [0.0]])  # no base action beats the actor: no BC term
    loss, m = actor_loss(a_actor, q_actor, a_base, q_base, 0.02, bc_filter=False, action_l2=1.0)
    assert float(m["action_l2"]) == pytest.approx(0.375)
    assert float(loss) == pytest.approx(-0.02 * (0.3 - 0.375))
    plain, _ = actor_loss(a_actor, q_actor, a_base, q_base, 0.02, bc_filter=False)
    assert float(plain) == pytest.approx(-0.02 * 0.3)  # off by default
