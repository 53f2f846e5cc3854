"""Learning: iterations of collect, store and `updates_per_iter` gradient steps, in `lax.scan`."""

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from ddpgwb_jax.agent.core import ACTOR_FIELDS, Agent, Batches
from ddpgwb_jax.config import TrainConfig
from ddpgwb_jax.training.records import TrainState


def masked_mean(x: jax.Array, mask: jax.Array) -> jax.Array:
    """Mean of x where mask (0 where the mask is empty)."""
    return jnp.sum(jnp.where(mask, x, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


def make_update_step(cfg: TrainConfig, agent: Agent, batches: Batches) -> Callable:
    """`update_step(carry, i)` for `lax.scan`: one gradient step, kept only where it is active.

    The carry is (agent state, replay, algo data, key, active steps, actor on). Steps from
    `active` on (the warm-up ramp) leave the agent as it was; until `actor on` (the critic
    burn-in of `agent.actor_delay`), so do the actor and its target.
    """
    a = cfg.agent

    def update_step(carry, i):
        agent_state, replay, demos, key, active, actor_on = carry
        key, key_sample, key_demo = jax.random.split(key, 3)
        batch, is_demo = batches.sample(replay, demos, key_sample, key_demo)
        new_state, metrics = agent.update(agent_state, batch, is_demo)
        ok = i < active
        actor_ok = ok & actor_on if a.actor_delay else ok

        def kept(name):
            mask = actor_ok if name in ACTOR_FIELDS else ok
            return jax.tree.map(lambda n, o: jnp.where(mask, n, o), getattr(new_state, name),
                                getattr(agent_state, name))

        agent_state = new_state.replace(**{f.name: kept(f.name)
                                           for f in dataclasses.fields(new_state)})
        return (agent_state, replay, demos, key, active, actor_on), (metrics, ok)

    return update_step


def make_learn(cfg: TrainConfig, agent: Agent, buffer, batches: Batches,
               collect_step: Callable, image: bool) -> Callable:
    """`learn(ts) -> (ts, metrics)`: the period's training part, `iters_per_eval` iterations.

    Each iteration collects `collect_steps` steps of every env, stores them, then takes up to
    `updates_per_iter` gradient steps (none before the buffer can be sampled; with
    `warmup_ramp`, at most 5 |buffer| / batch_size). The metrics are means over the steps taken.
    """
    n_collect, n_envs, n_updates, a = (cfg.collect_steps, cfg.num_envs, cfg.updates_per_iter,
                                       cfg.agent)
    update_step = make_update_step(cfg, agent, batches)

    def iteration(ts: TrainState, _):
        ts, transitions = jax.lax.scan(collect_step, ts, None, length=n_collect)
        rows = jax.tree.map(lambda x: x.reshape(n_collect * n_envs, *x.shape[2:]), transitions)
        replay = buffer.add(ts.replay, rows, ts.frames) if image else buffer.add(ts.replay, rows)
        active = jnp.where(buffer.can_sample(replay), n_updates, 0)
        if cfg.warmup_ramp:
            active = jnp.minimum(active, 5 * replay.size // a.batch_size)
        key, key_update = jax.random.split(ts.key)
        actor_on = ts.env_steps >= a.actor_delay
        (agent_state, *_), (metrics, ok) = jax.lax.scan(
            update_step, (ts.agent, replay, ts.demos, key_update, active, actor_on),
            jnp.arange(n_updates))
        ts = ts.replace(agent=agent_state, replay=replay, key=key)
        return ts, ({k: metrics[k] for k in ("critic_loss", "actor_loss", "bc_mask")}, ok)

    def learn(ts: TrainState) -> tuple[TrainState, dict]:
        ts, (metrics, ok) = jax.lax.scan(iteration, ts, None, length=cfg.iters_per_eval)
        return ts, {k: masked_mean(v, ok) for k, v in metrics.items()}

    return learn
