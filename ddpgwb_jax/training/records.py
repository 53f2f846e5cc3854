"""The records of a training run: what a seed carries between periods and what a period reports."""

from typing import Callable, NamedTuple

import jax
from flax import struct

from ddpgwb_jax.agent.core import Agent, AgentState
from ddpgwb_jax.buffer import ReplayState
from ddpgwb_jax.evaluation import Tally


class PeriodStats(NamedTuple):
    """A period's training figures at its end, kept until its actor's evaluation is done."""

    env_steps: jax.Array
    episodes: jax.Array
    successes: jax.Array
    updates: jax.Array
    critic_loss: jax.Array
    actor_loss: jax.Array
    bc_mask: jax.Array


@struct.dataclass
class PendingEval:
    """eval_overlap: the evaluations under way, stepped with the training envs.

    Every leaf has a leading slot axis [eval_slots], the oldest evaluation first.
    """

    params: object  # the actor under test
    key: jax.Array  # its evaluation key (the key a separate evaluation would have used)
    env_state: object  # the test episodes' env states, leading axis [eval_episodes]
    tally: Tally
    stats: PeriodStats  # the period's figures for its row of the learning curve
    active: jax.Array  # bool: an evaluation is under way in the slot (false before it starts)


@struct.dataclass
class TrainState:
    """Everything a seed carries from one period to the next (and what a checkpoint holds)."""

    agent: AgentState
    replay: ReplayState
    env_state: object  # the envs' states, leading axis [num_envs]
    demos: ReplayState | None  # the algo's own data (ddpgfd: its demos), else None
    key: jax.Array
    env_steps: jax.Array  # [] int32 env steps taken (all envs of the seed)
    episodes: jax.Array  # [] int32 training episodes finished
    successes: jax.Array  # [] int32 training episodes that ended in success
    evals: jax.Array  # [] int32 evaluation periods done
    best_actor_params: object
    best_success: jax.Array  # [] float32 best evaluation success so far (-1 before the first)
    frames: jax.Array | None = None  # obs=image: uint8 [num_envs, views, H, W, 3] current frames
    pending: PendingEval | None = None  # eval_overlap: the evaluations under way


class PeriodRecord(NamedTuple):
    """What one evaluation period reports (one row of the learning curve)."""

    env_steps: jax.Array  # env steps at the evaluation
    eval_success: jax.Array  # noise-free success rate of the current actor
    eval_steps: jax.Array  # mean steps of its successful episodes
    eval_misbehaviour: jax.Array  # rate of tipped cups / objects off the table
    train_success: jax.Array  # success rate of all executed training episodes so far
    train_episodes: jax.Array  # training episodes finished so far
    epsilon: jax.Array  # probability of a base action at the end of the period
    critic_loss: jax.Array  # mean over the period's gradient steps
    actor_loss: jax.Array
    bc_mask: jax.Array  # fraction of the batch where a base action beats mu(s)
    updates: jax.Array  # gradient steps taken so far


class TestRecord(NamedTuple):
    """The final test of the best actor."""

    success: jax.Array
    mean_steps: jax.Array
    misbehaviour: jax.Array
    best_eval_success: jax.Array
    train_success: jax.Array


class TrainOutput(NamedTuple):
    """What a whole run returns: the final state, the per-period curves, the final test."""

    state: TrainState
    curves: PeriodRecord  # leaves [num_evals]
    test: TestRecord


class Trainer(NamedTuple):
    """Pure per-seed functions of one training run."""

    init: Callable[[jax.Array], TrainState]
    run_period: Callable[[TrainState], tuple[TrainState, PeriodRecord]]
    test: Callable[[TrainState], TestRecord]
    train: Callable[[jax.Array], TrainOutput]
    agent: Agent
    # The pieces of a period and of the test, for a host loop that compiles each once and
    # reuses `score` for the periodic evaluations and the final test alike.
    learn: Callable
    score: Callable
    eval_key: Callable
    record: Callable
    test_keys: Callable
    test_record: Callable
    # eval_overlap: `learn_overlapped(ts) -> (ts, record)` runs a period while it steps the
    # evaluations under way and returns the row of the oldest, which finishes with it (the
    # period `eval_slots` periods earlier); `record_pending` takes the row of the oldest
    # evaluation under way when it has finished on its own (`score` of its actor with its
    # key, `first_pending`), at the end and before a checkpoint.
    overlap: bool = False
    eval_slots: int = 0
    first_pending: Callable | None = None
    learn_overlapped: Callable | None = None
    record_pending: Callable | None = None
    # obs=image: `strip_frames(ts)` leaves the frames out of a state (for its checkpoint) and
    # `restore_frames(ts)` renders them again from the qpos it keeps (`frame_codec`)
    strip_frames: Callable | None = None
    restore_frames: Callable | None = None

