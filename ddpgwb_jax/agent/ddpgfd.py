"""DDPG w/ BC + Demo (Nair et al. 2018), SPEC §4.

Plain DDPG exploration and critic target; the Q-filtered BC term pulls mu(s) towards the
demonstrated action, on demo rows only. The demos are successful base-controller episodes,
collected on device into their own replay buffer before training; every batch is `demo_batch`
demo rows followed by `batch_size` agent rows.
"""

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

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
from ddpgwb_jax.buffer import Buffer, ReplayState, make_buffer
from ddpgwb_jax.config import AgentConfig, TrainConfig
from ddpgwb_jax.episode import Step, run_episode
from ddpgwb_jax.evaluation import chunk_size
from ddpgwb_jax.types import Transition


class Demos(NamedTuple):
    """The demo buffer's functions and how a mixed batch is laid out."""

    buffer: Buffer  # samples the demo rows of every batch
    batch_size: int  # demo rows per batch (the first rows, before the agent's batch_size rows)
    is_demo: jax.Array  # [demo_batch + batch_size] bool: True for the demo rows
    collect: Callable[[jax.Array, ReplayState], ReplayState]


def make_demos(cfg: TrainConfig, env, controller: Callable[[jax.Array], jax.Array],
               max_batch: int | None = None) -> Demos:
    """Builds the demo collector of a run.

    `collect(key, template)` runs `demo_attempts` noise-free episodes of `controller` (at once,
    or in chunks of at most `max_batch`) and keeps every transition (up to each episode's end)
    of the first `demo_episodes` that succeed.

    Args:
      cfg: the run's config (demo_episodes, demo_attempts, demo_batch, batch size).
      env: the task's env.
      controller: the base controller that demonstrates.
      max_batch: most episodes stepped at once; more run as sequential chunks, with the same
        episodes (per-episode reset keys) and the same demos as one batch. None: all at once,
        or on the CPU chunks of `evaluation.CPU_MAX_BATCH` (XLA:CPU stalls idle on larger MJX
        batches, as in `evaluation.evaluate`).

    Returns:
      Demos.
    """
    n_demo = cfg.demo_batch
    capacity = cfg.demo_episodes * cfg.episode_length
    buffer = make_buffer(capacity, n_demo, min_size=1)
    attempts, horizon = cfg.demo_attempts, cfg.episode_length
    chunk = chunk_size(attempts, max_batch)

    def episode(reset_key: jax.Array):
        """One attempt: (success [], transitions [horizon, ...], alive [horizon])."""

        def emit(s: Step):
            return Transition(obs=s.state.obs, action=s.action, reward=s.next.reward,
                              terminated=s.next.terminated, truncated=s.next.truncated,
                              next_obs=s.next.obs, t=s.state.t), s.alive

        _, tally, (trs, alive) = run_episode(env, controller, reset_key, horizon, emit=emit)
        return tally.success, trs, alive

    def collect(key: jax.Array, template: ReplayState) -> ReplayState:
        # vmapped over chunks of `chunk` attempts, the chunks in sequence: [attempts, ...]
        success, trs, alive = jax.lax.map(episode, jax.random.split(key, attempts),
                                          batch_size=chunk)
        trs, alive = jax.tree.map(lambda x: jnp.moveaxis(x, 0, 1), (trs, alive))  # time first
        chosen = success & (jnp.cumsum(success) <= cfg.demo_episodes)  # [attempts]
        keep = (alive & chosen[None]).reshape(-1)  # [horizon * attempts]
        flat = jax.tree.map(lambda x: x.reshape(horizon * attempts, *x.shape[2:]), trs)
        slot = jnp.where(keep, jnp.cumsum(keep) - 1, capacity)  # out of range: dropped
        empty = buffer.init(jax.tree.map(lambda x: x[0], template.data))
        data = jax.tree.map(lambda buf, x: buf.at[slot].set(x.astype(buf.dtype), mode="drop"),
                            empty.data, flat)
        size = jnp.minimum(jnp.sum(keep), capacity).astype(jnp.int32)
        return ReplayState(data=data, ptr=size % capacity, size=size)

    is_demo = jnp.arange(n_demo + cfg.agent.batch_size) < n_demo
    return Demos(buffer=buffer, batch_size=n_demo, is_demo=is_demo, collect=collect)


def make_agent(cfg: AgentConfig, spec: AgentSpec) -> Agent:
    """DDPG whose actor clones the demo rows' actions where the critic prefers them."""
    nets = make_nets(cfg, spec)

    def act(actor_params, obs: jax.Array, frames: jax.Array | None = None) -> jax.Array:
        return nets.pi(actor_params, obs, frames)

    update = make_update(cfg, nets, stored_action_guides, base_targets=False)
    return Agent(init=nets.init, explore=ddpg_explore(cfg, nets, spec.act_dim), act=act,
                 update=update)


def make_batches(cfg: TrainConfig, env, controllers, buffer: Buffer) -> Batches:
    """The first controller's demos, collected once; batches of demo rows then agent rows."""
    del buffer  # the agent rows come from a uniform buffer of batch_size rows
    demo = make_demos(cfg, env, controllers[0])
    agent_rows = make_buffer(cfg.buffer_capacity, cfg.agent.batch_size)

    def sample(replay: ReplayState, demos: ReplayState, key: jax.Array, key_demo: jax.Array):
        batch = jax.tree.map(lambda d, x: jnp.concatenate([d, x]),
                             demo.buffer.sample(demos, key_demo), agent_rows.sample(replay, key))
        return batch, demo.is_demo

    return Batches(init=demo.collect, sample=sample)


ALGORITHM = Algorithm(make_agent=make_agent, make_batches=make_batches)
