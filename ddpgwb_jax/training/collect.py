"""Collecting: one step of every training env (and of the overlapped test episodes under way)."""

from typing import Callable

import jax
import jax.numpy as jnp

from ddpgwb_jax import evaluation
from ddpgwb_jax.agent.core import Agent
from ddpgwb_jax.config import TrainConfig
from ddpgwb_jax.training.records import PendingEval, TrainState
from ddpgwb_jax.types import Transition


def flat(tree, n: int):
    """Merges the two leading axes of every leaf (n: their product)."""
    return jax.tree.map(lambda x: x.reshape(n, *x.shape[2:]), tree)


def split(tree, k: int, m: int):
    """[k * m, ...] -> [k, m, ...]."""
    return jax.tree.map(lambda x: x.reshape(k, m, *x.shape[1:]), tree)


def make_step_envs(cfg: TrainConfig, env, agent: Agent, slots: int) -> Callable:
    """`step_envs(ts, actions) -> (next env states, ts)`: steps the training envs.

    With `slots` > 0 the test episodes under way (`ts.pending`) step in the same batch.
    """
    n_envs, horizon = cfg.num_envs, env.config.episode_length

    def eval_actions(p: PendingEval) -> jax.Array:
        return jax.vmap(agent.act, in_axes=(None, 0))(p.params, p.env_state.obs)

    def eval_reached(p: PendingEval, env_state) -> PendingEval:
        return p.replace(env_state=env_state,
                         tally=evaluation.advance(p.tally, env_state, horizon))

    def step_envs(ts: TrainState, actions: jax.Array):
        if not slots:
            return jax.vmap(env.step)(ts.env_state, actions), ts
        p, n_eval = ts.pending, slots * cfg.eval_episodes
        both = jax.tree.map(lambda x, y: jnp.concatenate([x, y]), ts.env_state,
                            flat(p.env_state, n_eval))
        eval_act = flat(jax.vmap(eval_actions)(p), n_eval)
        stepped = jax.vmap(env.step)(both, jnp.concatenate([actions, eval_act]))
        reached = split(jax.tree.map(lambda x: x[n_envs:], stepped), slots, cfg.eval_episodes)
        ts = ts.replace(pending=jax.vmap(eval_reached)(p, reached))
        return jax.tree.map(lambda x: x[:n_envs], stepped), ts

    return step_envs


def make_collect_step(cfg: TrainConfig, env, agent: Agent, epsilon: Callable,
                      render: Callable | None, slots: int) -> Callable:
    """`collect_step(ts, _) -> (ts, transitions [num_envs, ...])` for `lax.scan`.

    Every env acts by `agent.explore`; envs whose episode ended are reset fully, while the
    stored transition keeps the true next state. With `render` (image policies) the frames of
    s_{t+1} and of the fresh episodes' first states are rendered in one batch.
    """
    n_envs, image = cfg.num_envs, render is not None
    step_envs = make_step_envs(cfg, env, agent, slots)

    def collect_step(ts: TrainState, _):
        key, key_act, key_reset = jax.random.split(ts.key, 3)
        actions, stored = jax.vmap(agent.explore, in_axes=(None, 0, None, 0, 0))(
            ts.agent, ts.env_state.obs, epsilon(ts.env_steps), jax.random.split(key_act, n_envs),
            ts.frames)
        nxt, ts = step_envs(ts, actions)
        done = nxt.terminated | nxt.truncated
        fresh = jax.vmap(env.reset)(jax.random.split(key_reset, n_envs))
        next_frames = fresh_frames = None
        if image:  # s_{t+1} and the fresh episodes' first states, in one batch
            both = jax.tree.map(lambda x, f: jnp.concatenate([x, f]), nxt.data, fresh.data)
            rendered = jax.vmap(render)(both)
            # the buffer keeps s_{t+1}'s frames where it truncated: the next slot shows the
            # next episode's start
            next_frames, fresh_frames = rendered[:n_envs], rendered[n_envs:]
        transition = Transition(obs=ts.env_state.obs, action=stored, reward=nxt.reward,
                                terminated=nxt.terminated, truncated=nxt.truncated,
                                next_obs=nxt.obs, t=ts.env_state.t, frames=ts.frames,
                                next_frames=next_frames,
                                qpos=ts.env_state.data.qpos if image else None,
                                next_qpos=nxt.data.qpos if image else None)

        def where_done(f, x):
            return jnp.where(done.reshape(-1, *([1] * (x.ndim - 1))), f, x)

        env_state = jax.tree.map(where_done, fresh, nxt)
        # the frames each env acts from next: s_{t+1}'s, or the fresh episode's where reset
        frames = where_done(fresh_frames, next_frames) if image else None
        ts = ts.replace(env_state=env_state, frames=frames, key=key,
                        env_steps=ts.env_steps + n_envs, episodes=ts.episodes + jnp.sum(done),
                        successes=ts.successes + jnp.sum(done & nxt.success))
        return ts, transition

    return collect_step
