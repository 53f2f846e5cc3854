"""Hindsight Experience Replay (Andrychowicz et al. 2017) on the device replay buffer.

The goal is where the moved object (object 0) must end up: object 1's position plus a per-task
offset (on top of the purple cube; on the bottom of the cup). The policy and the critic see the
observation with the goal appended. `future` relabelling: with probability `future_p` a sampled
transition's goal becomes the object's position at a later step of the same episode, and the
sparse reward is recomputed for it (1 within `GOAL_TOLERANCE` of the goal).

Consecutive steps of one env lie `num_envs` slots apart in the buffer (the collector writes
[collect_steps, num_envs] blocks in time order), and each transition stores its step index in
the episode, so a candidate k steps ahead belongs to the same episode exactly when its step
index is k more and it was written after the sampled one.
"""

from typing import Callable

import jax
import jax.numpy as jnp

from ddpgwb_jax import tasks
from ddpgwb_jax.agent.core import (
    Agent,
    AgentSpec,
    Algorithm,
    Batches,
    ddpg_explore,
    make_nets,
    make_update,
    stored_action_guides,
)
from ddpgwb_jax.buffer import Buffer, ReplayState
from ddpgwb_jax.config import AgentConfig, TrainConfig
from ddpgwb_jax.obs_layout import OBJ0_POS, OBJ1_POS
from ddpgwb_jax.types import Transition

ACHIEVED = OBJ0_POS  # the achieved goal: object 0's position
TARGET = OBJ1_POS  # the goal is object 1's position plus the task's offset
GOAL_TOLERANCE = 0.02


def goal_offset(task: str) -> tuple[float, float, float]:
    """Where object 0 should end up, from object 1's centre (the task's `her_goal`)."""
    return tasks.load(task).her_goal


def desired_goal(obs: jax.Array, offset) -> jax.Array:
    """[..., 20] -> [..., 3] where object 0 should go."""
    return obs[..., TARGET] + jnp.asarray(offset, obs.dtype)


def with_goal(obs: jax.Array, goal: jax.Array) -> jax.Array:
    """The goal-conditioned input: obs with the goal appended."""
    return jnp.concatenate([obs, goal], axis=-1)


def goal_reward(next_obs: jax.Array, goal: jax.Array) -> jax.Array:
    """1.0 where the achieved goal in next_obs lies within GOAL_TOLERANCE of `goal`, else 0.0."""
    return (jnp.linalg.norm(next_obs[..., ACHIEVED] - goal, axis=-1) < GOAL_TOLERANCE).astype(
        jnp.float32)


def make_her_sampler(
    capacity: int, batch_size: int, num_envs: int, horizon: int, offset, future_p: float = 0.8
) -> Callable[[ReplayState, jax.Array], Transition]:
    """Builds `sample(replay, key) -> batch` of goal-conditioned, relabelled transitions.

    Args:
      capacity: buffer slots.
      batch_size: transitions per batch.
      num_envs: envs per seed (the stride between an env's consecutive steps).
      horizon: episode length (the furthest a future goal can lie).
      offset: the task's goal offset from object 1.
      future_p: probability of relabelling with a future achieved goal.

    Returns:
      The sampler; batches have observations [B, 23] (goal appended) and recomputed rewards.
    """

    def sample(replay: ReplayState, key: jax.Array) -> Transition:
        key_idx, key_k, key_p = jax.random.split(key, 3)
        n_filled = jnp.maximum(replay.size, 1)
        # Slots in write order: slot 0 is the oldest when the buffer has wrapped.
        oldest = jnp.where(replay.size == capacity, replay.ptr, 0)
        age = jax.random.randint(key_idx, (batch_size,), 0, n_filled)  # position in write order
        idx = (oldest + age) % capacity
        k = jax.random.randint(key_k, (batch_size,), 0, horizon)
        later = age + k * num_envs
        j = (oldest + jnp.minimum(later, n_filled - 1)) % capacity
        data = replay.data
        same_episode = (later < n_filled) & (data.t[j] == data.t[idx] + k)
        relabel = same_episode & (jax.random.uniform(key_p, (batch_size,)) < future_p)
        obs, next_obs = data.obs[idx], data.next_obs[idx]
        goal = jnp.where(relabel[:, None], data.next_obs[j][:, ACHIEVED],
                         desired_goal(obs, offset))
        reward = goal_reward(next_obs, goal)
        failed = data.terminated[idx] & (data.reward[idx] == 0)  # e.g. a tipped cup
        return Transition(obs=with_goal(obs, goal), action=data.action[idx], reward=reward,
                          terminated=(reward > 0) | failed, truncated=data.truncated[idx],
                          next_obs=with_goal(next_obs, goal), t=data.t[idx])

    return sample


def make_agent(cfg: AgentConfig, spec: AgentSpec) -> Agent:
    """Goal-conditioned DDPG.

    The networks see the observation with the task's goal appended (scaled like object 0's
    position); `act` and `explore` append the desired goal themselves.
    """
    offset = goal_offset(spec.task)
    nets = make_nets(cfg, spec, appended=ACHIEVED)

    def policy_input(obs):
        return with_goal(obs, desired_goal(obs, offset))

    def act(actor_params, obs: jax.Array, frames: jax.Array | None = None) -> jax.Array:
        return nets.pi(actor_params, policy_input(obs), frames)

    update = make_update(cfg, nets, stored_action_guides, base_targets=False)
    return Agent(init=nets.init, explore=ddpg_explore(cfg, nets, spec.act_dim, policy_input),
                 act=act, update=update)


def make_batches(cfg: TrainConfig, env, controllers, buffer: Buffer) -> Batches:
    """No data of its own; batches relabelled by `make_her_sampler`."""
    del env, controllers, buffer
    sample = make_her_sampler(cfg.buffer_capacity, cfg.agent.batch_size, cfg.num_envs,
                              cfg.episode_length, goal_offset(cfg.task))
    return Batches(init=lambda key, template: None,
                   sample=lambda replay, data, key, key_data: (sample(replay, key), None))


ALGORITHM = Algorithm(make_agent=make_agent, make_batches=make_batches)
