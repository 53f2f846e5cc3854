"""Actor and critic of the paper (SPEC §3): 2 x 256 ReLU MLPs; tanh actor, sigmoid critic.

The critic ends in a sigmoid because with a 0/1 success reward every return lies in [0, 1].
"""

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


class Actor(nn.Module):
    """mu(s): obs [..., obs_dim] -> action [..., act_dim] in (-1, 1)."""

    act_dim: int = 5
    hidden: Sequence[int] = (256, 256)

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = obs
        for h in self.hidden:
            x = nn.relu(nn.Dense(h)(x))
        return jnp.tanh(nn.Dense(self.act_dim)(x))


class Critic(nn.Module):
    """Q(s, a): obs [..., obs_dim], action [..., act_dim] -> [...] in (0, 1)."""

    hidden: Sequence[int] = (256, 256)

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([obs, action], axis=-1)
        for h in self.hidden:
            x = nn.relu(nn.Dense(h)(x))
        return nn.sigmoid(nn.Dense(1)(x))[..., 0]
