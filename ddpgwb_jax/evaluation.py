"""On-device evaluation of any policy: episodes vmapped, steps in `lax.scan`.

A policy is a pure function `obs [obs_dim] -> action [act_dim]` (a base controller, or a network
with its parameters closed over), so scripted and learned policies share one path.
"""

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from ddpgwb_jax.episode import Tally, advance, run_episode, start_tally

__all__ = ["CPU_MAX_BATCH", "EvalMetrics", "Tally", "advance", "chunk_size", "evaluate",
           "metrics_of", "start_tally", "summarize", "sums"]

# XLA:CPU (jax 0.10) stalls, idle, on MJX batches of about 100 envs and more; on the CPU the
# episodes run in sequential chunks of at most this many.
CPU_MAX_BATCH = 64


def chunk_size(num_episodes: int, max_batch: int | None) -> int:
    """The largest divisor of num_episodes that is at most max_batch (CPU default above)."""
    if max_batch is None:
        max_batch = CPU_MAX_BATCH if jax.default_backend() == "cpu" else num_episodes
    return max(d for d in range(1, min(max_batch, num_episodes) + 1) if num_episodes % d == 0)


class EvalMetrics(NamedTuple):
    """Per-episode outcomes of an evaluation (leading axis: episodes)."""

    success: jax.Array  # [E] bool: the episode ended in success
    steps: jax.Array  # [E] int32: control steps until the episode ended (or the limit)
    misbehaviour: jax.Array  # [E] bool: a cup tipped or an object left the table
    ret: jax.Array  # [E] float: sum of rewards until the episode ended


def summarize(m: EvalMetrics) -> dict[str, float]:
    """Success rate, mean steps of successful episodes, misbehaviour rate and mean return."""
    n_success = jnp.sum(m.success)
    return {
        "episodes": int(m.success.shape[0]),
        "success_rate": float(jnp.mean(m.success)),
        "mean_steps": float(jnp.sum(jnp.where(m.success, m.steps, 0)) / jnp.maximum(n_success, 1)),
        "misbehaviour_rate": float(jnp.mean(m.misbehaviour)),
        "mean_return": float(jnp.mean(m.ret)),
    }


def metrics_of(tally: Tally) -> EvalMetrics:
    """The per-episode outcomes of a finished tally."""
    return EvalMetrics(success=tally.success, steps=tally.steps, misbehaviour=tally.misbehaved,
                       ret=tally.ret)


def sums(m: EvalMetrics) -> jax.Array:
    """[3] float32: successes, steps summed over the successful episodes, misbehaviours."""
    steps = jnp.sum(jnp.where(m.success, m.steps, 0))
    return jnp.stack([jnp.sum(m.success), steps, jnp.sum(m.misbehaviour)]).astype(jnp.float32)


def evaluate(
    policy: Callable[[jax.Array], jax.Array],
    env,
    key: jax.Array,
    num_episodes: int,
    max_steps: int | None = None,
    step_limit: jax.Array | int | None = None,
    render: Callable | None = None,
    policy_key: jax.Array | None = None,
    max_batch: int | None = None,
) -> EvalMetrics:
    """Runs `num_episodes` episodes of `policy` in `env`, all at once; pure and jit-able.

    Each episode's outcome is taken at its first `terminated | truncated`; later steps of a
    finished episode are masked out (the batch keeps stepping until the longest ends).

    Args:
      policy: pure `obs -> action`.
      env: an env with `reset(key)`, `step(state, action)` and `config.episode_length`.
      key: PRNG key for the episodes' initial states.
      num_episodes: episodes to run (static).
      max_steps: scan length (static); defaults to the env's episode length.
      step_limit: episodes also end after this many steps; may be traced, so runs with
        different limits up to `max_steps` share one compile. Defaults to `max_steps`.
      render: image policies: `mjx.Data -> frames`; the policy is then `(obs, frames) -> action`.
      policy_key: stochastic policies: the policy also takes a key (last), a fresh one per
        episode and step, split from this.
      max_batch: most episodes stepped at once; more run as sequential chunks with the same
        per-episode keys (so the same outcomes). Defaults to all at once, or CPU_MAX_BATCH on
        the CPU.

    Returns:
      EvalMetrics with a leading [num_episodes] axis.
    """
    horizon = max_steps or env.config.episode_length
    step_limit = horizon if step_limit is None else step_limit
    chunk = chunk_size(num_episodes, max_batch)
    reset_keys = jax.random.split(key, num_episodes)
    # [episodes, horizon]: episode i's policy key at each step, whatever chunk it runs in
    step_keys = (None if policy_key is None else
                 jax.vmap(lambda k: jax.random.split(k, num_episodes), out_axes=1)(
                     jax.random.split(policy_key, horizon)))

    def episode(reset_key, keys):
        """One episode from its reset key and its policy keys [horizon] (or None)."""
        _, tally, _ = run_episode(env, policy, reset_key, horizon, xs=keys, render=render,
                                  step_limit=step_limit)
        return metrics_of(tally)

    # vmapped over chunks of `chunk` episodes, the chunks in sequence: [episodes, ...]
    return jax.lax.map(lambda a: episode(*a), (reset_keys, step_keys), batch_size=chunk)
