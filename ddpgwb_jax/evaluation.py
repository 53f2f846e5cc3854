"""On-device evaluation of any policy: episodes vmapped, steps in `lax.scan`.

A policy is a pure function `obs [obs_dim] -> action [act_dim]` (a base controller, or a network
with its parameters closed over), so scripted and learned policies share one path.
"""

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp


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


def evaluate(
    policy: Callable[[jax.Array], jax.Array],
    env,
    key: jax.Array,
    num_episodes: int,
    max_steps: int | None = None,
    step_limit: jax.Array | int | None = None,
    render: Callable | None = None,
    policy_key: jax.Array | None = None,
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

    Returns:
      EvalMetrics with a leading [num_episodes] axis.
    """
    horizon = max_steps or env.config.episode_length
    step_limit = horizon if step_limit is None else step_limit
    state = jax.vmap(env.reset)(jax.random.split(key, num_episodes))
    bad = jnp.zeros(num_episodes, bool)
    init = (state, jnp.zeros(num_episodes, bool), bad, bad, jnp.zeros(num_episodes, jnp.int32),
            jnp.zeros(num_episodes))

    def body(carry, step_key):
        state, done, success, misbehaved, steps, ret = carry
        inputs = [state.obs] if render is None else [state.obs, jax.vmap(render)(state.data)]
        if policy_key is not None:
            inputs.append(jax.random.split(step_key, num_episodes))
        action = jax.vmap(policy)(*inputs)
        state = jax.vmap(env.step)(state, action)
        live = ~done
        ret = ret + jnp.where(live, state.reward, 0.0)
        steps = steps + live.astype(jnp.int32)
        misbehaved = misbehaved | (live & (state.failure | state.off_table))
        success = success | (live & state.success)
        done = done | state.terminated | state.truncated | (steps >= step_limit)
        return (state, done, success, misbehaved, steps, ret), None

    step_keys = None if policy_key is None else jax.random.split(policy_key, horizon)
    (_, _, success, misbehaved, steps, ret), _ = jax.lax.scan(body, init, step_keys,
                                                              length=horizon)
    return EvalMetrics(success=success, steps=steps, misbehaviour=misbehaved, ret=ret)
