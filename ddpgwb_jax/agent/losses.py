"""DDPGwB losses as pure functions of Q-values (rlax style: `_tm1` is s_t, `_t` is s_{t+1}).

Paper §III: the base-controller bootstrap (Eq. 3 / Eq. 7) and the regularised actor loss
(Eq. 4 / Eq. 8). Q-values are computed by the caller, so each function is checked by hand.
"""

import chex
import jax
import jax.numpy as jnp


def bootstrap_target(
    r_t: jax.Array,
    terminated_t: jax.Array,
    q_t_actor: jax.Array,
    q_t_base: jax.Array,
    gamma: float,
    base_bootstrap: bool = True,
) -> jax.Array:
    """y = r + gamma (1 - terminated) max(Q'(s', mu'(s')), max_k Q'(s', b_k(s'))) (Eq. 3 / 7).

    Truncation is not an argument on purpose: a time-limit end still bootstraps.

    Args:
      r_t: [] reward.
      terminated_t: [] bool, s' is terminal.
      q_t_actor: [] Q'(s', mu'(s')) (mu' is the target actor, or mu without one).
      q_t_base: [K] Q'(s', b_k(s')) for the K base controllers.
      gamma: discount.
      base_bootstrap: when False, the plain DDPG target (the base actions are ignored).

    Returns:
      [] target y.
    """
    chex.assert_rank([r_t, q_t_actor, q_t_base], [0, 0, 1])
    best = jnp.maximum(q_t_actor, jnp.max(q_t_base)) if base_bootstrap else q_t_actor
    return r_t + gamma * (1.0 - terminated_t.astype(r_t.dtype)) * best


def critic_loss(q_tm1: jax.Array, target: jax.Array) -> jax.Array:
    """Mean squared Bellman error over a batch; the target carries no gradient."""
    return jnp.mean((q_tm1 - jax.lax.stop_gradient(target)) ** 2)


def actor_loss(
    a_actor: jax.Array,
    q_actor: jax.Array,
    a_base: jax.Array,
    q_base: jax.Array,
    bc_lambda: float,
    bc_filter: bool = True,
    action_l2: float = 0.0,
) -> tuple[jax.Array, dict]:
    """L = L_BC - lambda mean Q(s, mu(s)) over a batch (Eq. 4 / 8).

    L_BC pulls mu(s) towards the critic's best action among {mu(s)} and the base actions, only
    where a base action beats mu(s): per row the mean squared error over the action dimensions,
    then the masked sum over the batch divided by max(sum of the mask, 1) (the reference's form).

    Args:
      a_actor: [B, A] mu(s) (differentiated).
      q_actor: [B] Q(s, mu(s)) (differentiated through mu).
      a_base: [B, K, A] base actions at s.
      q_base: [B, K] Q(s, b_k(s)).
      bc_lambda: weight of the Q term.
      bc_filter: when False, no behaviour-cloning term (plain DDPG actor loss, scaled by lambda).
      action_l2: weight of the mean squared action against the mean Q (lambda scales both):
        L = L_BC - lambda (mean Q - action_l2 mean mu(s)^2). Residual RL uses it to keep its
        correction near zero wherever the critic's gradient is weak.

    Returns:
      (loss, metrics with the BC term, the Q term and the mask rate).
    """
    chex.assert_rank([a_actor, q_actor, a_base, q_base], [2, 1, 3, 2])
    best_k = jnp.argmax(q_base, axis=-1)
    best_base_q = jnp.max(q_base, axis=-1)
    best_base_a = jnp.take_along_axis(a_base, best_k[:, None, None], axis=1)[:, 0]
    mask = (best_base_q > jax.lax.stop_gradient(q_actor)).astype(a_actor.dtype)
    sq = jnp.mean((a_actor - jax.lax.stop_gradient(best_base_a)) ** 2, axis=-1)
    bc = jnp.sum(mask * sq) / jnp.maximum(jnp.sum(mask), 1.0)
    bc = bc if bc_filter else jnp.zeros_like(bc)
    q_term = jnp.mean(q_actor)
    l2 = jnp.mean(a_actor ** 2)
    loss = bc - bc_lambda * (q_term - action_l2 * l2)
    return loss, {"bc_loss": bc, "q_actor": q_term, "bc_mask": jnp.mean(mask), "action_l2": l2}
