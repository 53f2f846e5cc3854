"""Residual RL (Johannink et al. 2019; Silver et al. 2018), SPEC §4.

The env executes clip(b(s) + c mu_r(s)), b the first base controller and c the residual scale
(`residual_scale`); exploration noise is added to the residual (scaled by 1 / c, so it keeps its
size in the executed action). Critic and actor learn the residual by plain DDPG, with no
bootstrap or cloning from the base. The residual's output layer starts at zero, so training
starts from the base controller; the actor loss adds `residual_l2` times the mean squared
residual (as the DDPG + HER of residual policy learning penalises its actions), so that the
correction grows only where the critic's gradient outweighs it: under Adam, whose steps do not
shrink with the gradient, a residual without it is driven to its bounds within a few hundred
updates. `actor_delay` holds the actor still while the critic burns in.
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
    stored_action_guides,
)
from ddpgwb_jax.config import AgentConfig


def make_agent(cfg: AgentConfig, spec: AgentSpec) -> Agent:
    """Residual RL over the first of `spec.controllers`."""
    nets = make_nets(cfg, spec, zero_output=True)
    base, scale = spec.controllers[0], cfg.residual_scale

    def act(actor_params, obs: jax.Array, frames: jax.Array | None = None) -> jax.Array:
        return jnp.clip(base(obs) + scale * nets.pi(actor_params, obs, frames), -1.0, 1.0)

    def explore(state, obs: jax.Array, epsilon: jax.Array, key: jax.Array,
                frames: jax.Array | None = None):
        """(executed action, stored residual); epsilon plays no part."""
        del epsilon, frames
        _, _, noise = exploration_keys(key, cfg.noise_std, spec.act_dim)
        residual = jnp.clip(nets.pi(state.actor_params, obs, None) + noise / scale, -1.0, 1.0)
        return jnp.clip(base(obs) + scale * residual, -1.0, 1.0), residual

    update = make_update(cfg, nets, stored_action_guides, base_targets=False, bc=False,
                         action_l2=cfg.residual_l2)
    return Agent(init=nets.init, explore=explore, act=act, update=update)


ALGORITHM = Algorithm(make_agent=make_agent)
