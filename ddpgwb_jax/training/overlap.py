"""Overlapped evaluation (`eval_overlap`): a period's test episodes step with later periods' envs.

Each period's collecting also steps the test episodes of earlier periods in the same env batch,
with the outcomes and keys of a separate `score`. A period shorter than an episode carries the
evaluations of the last `eval_slots` periods at once, each for as many periods as its episodes
need, so no test step runs on its own. `PendingEval` leaves have a leading slot axis, the
oldest evaluation first.
"""

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from ddpgwb_jax import evaluation
from ddpgwb_jax.config import TrainConfig
from ddpgwb_jax.training.records import PendingEval, PeriodRecord, PeriodStats, TrainState
from ddpgwb_jax.training.scoring import Scoring


def eval_slots(cfg: TrainConfig, horizon: int) -> int:
    """Evaluations under way at once: each rides along for as many periods as an episode needs."""
    return -(-horizon // (cfg.iters_per_eval * cfg.collect_steps))


def start_eval(cfg: TrainConfig, env, params, key, stats: PeriodStats, active) -> PendingEval:
    """The test episodes' initial states: those `evaluate(..., key, eval_episodes)` starts."""
    env_state = jax.vmap(env.reset)(jax.random.split(key, cfg.eval_episodes))
    return PendingEval(params=params, key=key, env_state=env_state,
                       tally=evaluation.start_tally(cfg.eval_episodes), stats=stats,
                       active=jnp.asarray(active))


def idle_slots(cfg: TrainConfig, env, params, key, slots: int) -> PendingEval:
    """Placeholders until the first periods' actors are under test."""
    zero, nil = jnp.int32(0), jnp.float32(0.0)
    idle = start_eval(cfg, env, params, jax.random.fold_in(key, 0xE7A1),
                      PeriodStats(zero, zero, zero, zero, nil, nil, nil), False)
    return jax.tree.map(lambda x: jnp.stack([x] * slots), idle)


class Overlap(NamedTuple):
    """The overlapped period and the two functions that finish an evaluation on its own."""

    first_pending: Callable  # ts -> (actor, key) of the oldest evaluation under way
    record_pending: Callable  # (ts, sums) -> (ts, its PeriodRecord), from a separate score
    learn_overlapped: Callable  # ts -> (ts, PeriodRecord of the evaluation that finished)


def make_overlap(cfg: TrainConfig, env, learn: Callable, scoring: Scoring) -> Overlap:
    """The overlapped functions over a run's `learn` and its scoring."""
    def oldest_eval(ts: TrainState, slot=0) -> PendingEval:
        return jax.tree.map(lambda x: x[slot], ts.pending)

    def first_pending(ts: TrainState) -> tuple[object, jax.Array]:
        """(actor, key) of the oldest evaluation under way (slots are in age order, idle first)."""
        p = oldest_eval(ts, jnp.argmax(ts.pending.active))
        return p.params, p.key

    def record_pending(ts: TrainState, sums: jax.Array) -> tuple[TrainState, PeriodRecord]:
        """The row of the oldest evaluation under way, from its `score` run on its own."""
        slot = jnp.argmax(ts.pending.active)
        p = oldest_eval(ts, slot)
        ts, rec = scoring.record_eval(ts, p.stats, p.params, sums)
        return ts.replace(pending=ts.pending.replace(
            active=ts.pending.active.at[slot].set(False))), rec

    def learn_overlapped(ts: TrainState) -> tuple[TrainState, PeriodRecord]:
        """One period whose envs also carry the test episodes of the evaluations under way.

        Returns the state, with the evaluation of this period's actor started, and the row of
        the oldest evaluation, which finishes with this period (that of `eval_slots` periods
        earlier). The row means nothing when that slot held no evaluation (the first
        `eval_slots` periods, or after `record_pending`; the state is then left as it was).
        Outcomes, best actor and keys are those of learn, score, record.
        """
        ts, metrics = learn(ts)
        p = oldest_eval(ts)
        done, rec = scoring.record_eval(ts, p.stats, p.params,
                                        evaluation.sums(evaluation.metrics_of(p.tally)))
        keep = lambda n, o: jnp.where(p.active, n, o)  # noqa: E731
        ts = ts.replace(evals=keep(done.evals, ts.evals),
                        best_success=keep(done.best_success, ts.best_success),
                        best_actor_params=jax.tree.map(keep, done.best_actor_params,
                                                       ts.best_actor_params),
                        pending=ts.pending.replace(active=ts.pending.active.at[0].set(False)))
        new = start_eval(cfg, env, ts.agent.actor_params, scoring.eval_key(ts),
                         scoring.stats_of(ts, metrics), True)
        # slot 0 leaves, the others move up one, and the new evaluation takes the last slot
        pending = jax.tree.map(lambda x, n: jnp.concatenate([x[1:], n[None]]), ts.pending, new)
        return ts.replace(pending=pending), rec

    return Overlap(first_pending, record_pending, learn_overlapped)
