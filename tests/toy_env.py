"""A tiny deterministic 1-D env with the EnvState fields evaluate() and rollouts read."""

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct


@dataclasses.dataclass(frozen=True)
class ToyConfig:
    episode_length: int = 10


@struct.dataclass
class ToyState:
    obs: jax.Array  # [1] position
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    success: jax.Array  # reached x >= 1
    failure: jax.Array  # reached x <= -1
    off_table: jax.Array  # passed x < -0.9 on the way (a "misbehaviour" that does not end it)
    t: jax.Array


class ToyEnv:
    """x0 ~ U(-0.5, 0.5); x += 0.25 a; success at x >= 1, failure at x <= -1."""

    def __init__(self, config: ToyConfig | None = None):
        self.config = config or ToyConfig()
        self.obs_dim, self.act_dim = 1, 1

    def __eq__(self, other):  # two toy envs of one config are one env (a run's programs)
        return type(other) is type(self) and other.config == self.config

    def __hash__(self):
        return hash((type(self), self.config))

    def reset(self, key: jax.Array) -> ToyState:
        x = jax.random.uniform(key, (1,), minval=-0.5, maxval=0.5)
        false = jnp.zeros((), bool)
        return ToyState(x, jnp.zeros(()), false, false, false, false, false, jnp.int32(0))

    def step(self, state: ToyState, action: jax.Array) -> ToyState:
        x = state.obs + 0.25 * jnp.clip(action, -1.0, 1.0)
        success, failure = x[0] >= 1.0, x[0] <= -1.0
        t = state.t + 1
        return ToyState(x, success.astype(jnp.float32), success | failure,
                        t >= self.config.episode_length, success, failure, x[0] < -0.9, t)
