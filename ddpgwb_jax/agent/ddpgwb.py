"""DDPGwB (paper §III, Alg. 1): DDPG that explores, bootstraps and clones from base controllers.

- `explore`: Mixed Q-control (Eq. 1 / 5): with probability epsilon a random one of the K base
  actions, otherwise the critic's best of {mu(s)} and the base actions; plus Gaussian noise.
- `update`: one critic step on the base-controller bootstrap target (Eq. 3 / 7), one actor step
  on the Q-filtered BC loss (Eq. 4 / 8), Polyak averaging of both targets.
Base actions at s and s' are recomputed from the replayed observations by the pure controllers.
The only algorithm with image policies: the actor may see frames, the critic sees the state.
"""

import jax
import jax.numpy as jnp

from ddpgwb_jax.agent.core import (
    Agent,
    AgentSpec,
    Algorithm,
    exploration_keys,
    make_nets,
    make_update,
)
from ddpgwb_jax.config import AgentConfig


def make_agent(cfg: AgentConfig, spec: AgentSpec) -> Agent:
    """DDPGwB over K >= 1 base controllers.

    The switches mixed_q, base_bootstrap, bc_filter and target_actor of `cfg` select the
    paper's ablations.
    """
    nets = make_nets(cfg, spec)
    k, obs_dim = len(spec.controllers), spec.obs_dim

    def act(actor_params, obs: jax.Array, frames: jax.Array | None = None) -> jax.Array:
        return nets.pi(actor_params, obs, frames)

    def explore(state, obs: jax.Array, epsilon: jax.Array, key: jax.Array,
                frames: jax.Array | None = None):
        key_mix, key_member, noise = exploration_keys(key, cfg.noise_std, spec.act_dim)
        base = nets.base_actions(obs)  # [K, A]
        greedy = mu = nets.pi(state.actor_params, obs, frames)
        if cfg.mixed_q:
            candidates = jnp.concatenate([mu[None], base])  # [K + 1, A]
            q = nets.q_value(state.critic_params,
                             jnp.broadcast_to(obs, (len(candidates), obs_dim)), candidates)
            greedy = candidates[jnp.argmax(q)]
        member = jax.random.randint(key_member, (), 0, k)
        action = jnp.where(jax.random.uniform(key_mix) < epsilon, base[member], greedy)
        action = jnp.clip(action + noise, -1.0, 1.0)
        return action, action

    def guides(batch, is_demo):
        del is_demo
        base_tm1, base_t = nets.base_actions(jnp.stack([batch.obs, batch.next_obs]))  # one pass
        return base_tm1, base_t, jnp.ones(batch.obs.shape[0], bool)

    update = make_update(cfg, nets, guides, base_targets=True)
    return Agent(init=nets.init, explore=explore, act=act, update=update, q=nets.q_value)


ALGORITHM = Algorithm(make_agent=make_agent)
