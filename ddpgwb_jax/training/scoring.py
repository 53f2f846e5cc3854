"""Evaluating: noise-free test batches of the actor, the learning curve's rows, the final test.

`score(params, key)` runs one batch of `eval_episodes` test episodes; it serves both the periodic
evaluations and, called `test_episodes / eval_episodes` times with `test_keys`, the final test
of the best actor. `record` keeps the best actor and writes the period's row.
"""

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from ddpgwb_jax import evaluation
from ddpgwb_jax.agent.core import Agent
from ddpgwb_jax.config import TrainConfig
from ddpgwb_jax.training.records import PeriodRecord, PeriodStats, TestRecord, TrainState


class Scoring(NamedTuple):
    """A run's evaluation functions (all for one seed)."""

    score: Callable  # (actor_params, key) -> [3] sums of success, steps, misbehaviour
    eval_key: Callable  # ts -> the key of the current actor's evaluation
    stats_of: Callable  # (ts, metrics) -> PeriodStats at the period's end
    record_eval: Callable  # (ts, stats, params, sums) -> (ts, PeriodRecord)
    record: Callable  # (ts, metrics, sums) -> (ts, PeriodRecord) of the current actor
    test_keys: Callable  # ts -> keys of the final test's batches
    test_record: Callable  # (ts, sums) -> TestRecord
    test: Callable  # ts -> TestRecord of the best actor


def make_scoring(cfg: TrainConfig, env, agent: Agent, epsilon: Callable,
                 render: Callable | None) -> Scoring:
    """The evaluation functions of a run (`render`: image policies' renderer, else None)."""
    def score(actor_params, key: jax.Array) -> jax.Array:
        m = evaluation.evaluate(lambda *obs: agent.act(actor_params, *obs), env, key,
                                cfg.eval_episodes, render=render)
        return evaluation.sums(m)

    def eval_key(ts: TrainState) -> jax.Array:
        """The key of the evaluation of the current actor: the one after all those started."""
        started = ts.evals
        if ts.pending is not None:
            started = started + jnp.sum(ts.pending.active)
        return jax.random.fold_in(ts.key, started)

    def stats_of(ts: TrainState, metrics: dict) -> PeriodStats:
        return PeriodStats(env_steps=ts.env_steps, episodes=ts.episodes, successes=ts.successes,
                           updates=ts.agent.steps, critic_loss=metrics["critic_loss"],
                           actor_loss=metrics["actor_loss"], bc_mask=metrics["bc_mask"])

    def record_eval(ts: TrainState, stats: PeriodStats, params, sums: jax.Array):
        """Keeps the best actor and writes the row of the period that ended with `params`."""
        success = sums[0] / cfg.eval_episodes
        better = success >= ts.best_success
        best = jax.tree.map(lambda n, o: jnp.where(better, n, o), params, ts.best_actor_params)
        ts = ts.replace(evals=ts.evals + 1, best_actor_params=best,
                        best_success=jnp.maximum(success, ts.best_success))
        rec = PeriodRecord(
            env_steps=stats.env_steps, eval_success=success,
            eval_steps=sums[1] / jnp.maximum(sums[0], 1),
            eval_misbehaviour=sums[2] / cfg.eval_episodes,
            train_success=stats.successes / jnp.maximum(stats.episodes, 1),
            train_episodes=stats.episodes, epsilon=epsilon(stats.env_steps),
            critic_loss=stats.critic_loss, actor_loss=stats.actor_loss,
            bc_mask=stats.bc_mask, updates=stats.updates)
        return ts, rec

    def record(ts: TrainState, metrics: dict, sums: jax.Array):
        return record_eval(ts, stats_of(ts, metrics), ts.agent.actor_params, sums)

    def test_keys(ts: TrainState) -> jax.Array:
        """Keys of the final test's batches of `eval_episodes` (none is used by a period)."""
        base = jax.random.fold_in(ts.key, 1 << 30)
        return jax.random.split(base, cfg.test_episodes // cfg.eval_episodes)

    def test_record(ts: TrainState, sums: jax.Array) -> TestRecord:
        return TestRecord(success=sums[0] / cfg.test_episodes,
                          mean_steps=sums[1] / jnp.maximum(sums[0], 1),
                          misbehaviour=sums[2] / cfg.test_episodes,
                          best_eval_success=ts.best_success,
                          train_success=ts.successes / jnp.maximum(ts.episodes, 1))

    def test(ts: TrainState) -> TestRecord:
        sums = jnp.sum(jax.lax.map(lambda k: score(ts.best_actor_params, k), test_keys(ts)),
                       axis=0)
        return test_record(ts, sums)

    return Scoring(score, eval_key, stats_of, record_eval, record, test_keys, test_record, test)
