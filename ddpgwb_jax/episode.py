"""One episode of a policy in an env, in `lax.scan`: the primitive every rollout is built on.

Evaluation, demonstration collection, videos and the rollout CLI all run `run_episode` (vmapped
over episodes) and differ only in what they keep of each step (`emit`).
"""

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp


class Tally(NamedTuple):
    """Running outcomes of a batch of episodes, one step at a time (leading axis: episodes)."""

    done: jax.Array  # [E] bool: the episode has ended
    success: jax.Array  # [E] bool
    misbehaved: jax.Array  # [E] bool
    steps: jax.Array  # [E] int32
    ret: jax.Array  # [E] float


def start_tally(num_episodes: int | tuple) -> Tally:
    """A tally of `num_episodes` episodes (`()`: one, unbatched), none ended yet."""
    no = jnp.zeros(num_episodes, bool)
    return Tally(no, no, no, jnp.zeros(num_episodes, jnp.int32), jnp.zeros(num_episodes))


def advance(tally: Tally, state, step_limit) -> Tally:
    """Adds one env step (`state`: the states just reached) to the episodes still running.

    An episode's outcome is taken at its first `terminated | truncated` (or `step_limit` steps);
    later steps of a finished episode change nothing.
    """
    live = ~tally.done
    steps = tally.steps + live.astype(jnp.int32)
    return Tally(
        done=tally.done | state.terminated | state.truncated | (steps >= step_limit),
        success=tally.success | (live & state.success),
        misbehaved=tally.misbehaved | (live & (state.failure | state.off_table)),
        steps=steps,
        ret=tally.ret + jnp.where(live, state.reward, 0.0))


class Step(NamedTuple):
    """What `emit` sees of one control step."""

    state: object  # the env state acted from (s_t)
    frames: jax.Array | None  # its rendered views (with `render`), else None
    action: jax.Array  # the policy's action
    next: object  # the state reached (s_{t+1})
    alive: jax.Array  # [] bool: the episode had not ended before this step


def run_episode(env, policy: Callable, reset_key: jax.Array, horizon: int, *, xs=None,
                render: Callable | None = None, image_policy: bool = True, step_limit=None,
                freeze: bool = False, emit: Callable[[Step], object] | None = None):
    """Runs one episode of `policy` from `env.reset(reset_key)` for `horizon` steps; pure.

    Args:
      env: an env with `reset(key)` and `step(state, action)`.
      policy: `(obs[, frames][, x]) -> action`: frames with `render` and `image_policy`, x
        with `xs`.
      reset_key: the episode's reset key.
      horizon: scan length (static).
      xs: per-step policy inputs, leading axis [horizon] (a key or an action per step), or None.
      render: `mjx.Data -> frames` of each state acted from (the policy's view, and `Step`'s
        frames), or None.
      image_policy: with `render`, the policy takes the frames.
      step_limit: the episode's outcome is taken at its first terminated / truncated or after
        this many steps (may be traced); defaults to `horizon`.
      freeze: a finished episode stays in its last state (videos hold their last frame);
        otherwise the env keeps stepping and only the tally ignores it.
      emit: `Step -> pytree` kept per step (stacked [horizon, ...]), or None.

    Returns:
      (last state, Tally of the episode's outcome, emitted [horizon, ...] or None).
    """
    limit = horizon if step_limit is None else step_limit

    def body(carry, x):
        state, tally = carry
        frames = None if render is None else render(state.data)
        inputs = [state.obs] + ([frames] if frames is not None and image_policy else [])
        inputs += [] if x is None else [x]
        action = policy(*inputs)
        nxt = env.step(state, action)
        out = None if emit is None else emit(Step(state, frames, action, nxt, ~tally.done))
        new_tally = advance(tally, nxt, limit)
        if freeze:
            nxt = jax.tree.map(lambda o, n: jnp.where(tally.done, o, n), state, nxt)
        return (nxt, new_tally), out

    start = (env.reset(reset_key), start_tally(()))
    (state, tally), outs = jax.lax.scan(body, start, xs, length=horizon)
    return state, tally, outs
