"""The whole DDPGwB training run as pure functions: `make_train(cfg) -> Trainer`.

One *iteration* steps every env of a seed `collect_steps` times with Mixed Q-control, stores the
transitions in the device replay buffer, then takes `updates_per_iter` gradient steps, all in
`lax.scan`. One *evaluation period* is `iters_per_eval` iterations followed by a noise-free test
of `eval_episodes` episodes (SPEC §5: every 30 training episodes, 100 test episodes); the best
actor so far is kept. `Trainer.train(key)` runs every period and the final test of the best actor
in one function; the CLI calls the pieces itself so that it can report
progress and write checkpoints between periods; it compiles the period's training part and one
`score` program (a batch of `eval_episodes` test episodes), which serves both the periodic
evaluations and, called `test_episodes / eval_episodes` times, the final test. With
`eval_overlap` the CLI runs `learn_overlapped` instead: each period's collecting also steps the
test episodes of earlier periods in the same env batch, with the outcomes of a separate `score`.
A period shorter than an episode carries the evaluations of the last `eval_slots` periods at
once, each for as many periods as its episodes need, so no test step runs on its own.
Every function is for one seed: the caller vmaps over seeds, and nothing reduces across them.
"""

import dataclasses
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
from flax import struct

from ddpgwb_jax import evaluation, her
from ddpgwb_jax.agent.ddpgwb import ACTOR_FIELDS, Agent, AgentState, make_agent
from ddpgwb_jax.buffer import ReplayState, make_buffer
from ddpgwb_jax.config import TrainConfig
from ddpgwb_jax.demos import make_demos
from ddpgwb_jax.evaluation import Tally, evaluate
from ddpgwb_jax.frame_buffer import last_capacity_for, make_frame_buffer
from ddpgwb_jax.render import make_renderer
from ddpgwb_jax.types import Transition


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
    demos: ReplayState | None  # ddpgfd: successful base-controller episodes (else None)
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


def _masked_mean(x: jax.Array, mask: jax.Array) -> jax.Array:
    return jnp.sum(jnp.where(mask, x, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


def make_env_and_controllers(cfg: TrainConfig):
    """The task's env (with the run's episode length) and its K base controllers."""
    from ddpgwb_jax.controllers import make_controller
    from ddpgwb_jax.envs import EnvConfig, make_env

    env = make_env(cfg.task, EnvConfig(episode_length=cfg.episode_length))
    return env, [make_controller(cfg.task, v) for v in cfg.agent.controllers]


def agent_for(cfg: TrainConfig, env, controllers: Sequence[Callable],
              image_shape: tuple[int, ...] | None = None) -> Agent:
    """The run's agent: its algo's networks over the env's observation.

    The trainer and the loaders of finished runs build it here alike.
    """
    goal_offset = her.GOAL_OFFSET.get(cfg.task) if cfg.algo == "her" else None
    return make_agent(cfg.agent, env.obs_dim, env.act_dim, controllers, cfg.algo, goal_offset,
                      image_shape, getattr(env, "obs_scale", None),
                      getattr(env, "obs_features", None))


def make_train(cfg: TrainConfig, env=None,
               controllers: Sequence[Callable] | None = None) -> Trainer:
    """Builds the run's pure functions.

    Args:
      cfg: the run's config.
      env: an env with `reset`, `step`, `obs_dim`, `act_dim` and `config.episode_length`;
        defaults to the config's task.
      controllers: the base controllers; default to the config's `agent.controllers` of the task.

    Returns:
      Trainer(init, run_period, test, train, agent).
    """
    if env is None:
        env, default_controllers = make_env_and_controllers(cfg)
        controllers = default_controllers if controllers is None else controllers
    goal_offset = her.GOAL_OFFSET.get(cfg.task) if cfg.algo == "her" else None
    image = cfg.obs == "image"
    render_data = None
    if image:
        renderer = make_renderer(env.mj_model, height=cfg.image_size, width=cfg.image_size)
        render_data = renderer.render
        image_shape = (len(renderer.cameras), cfg.image_size, cfg.image_size, 3)
        buffer = make_frame_buffer(
            cfg.buffer_capacity, cfg.agent.batch_size, cfg.num_envs,
            last_capacity_for(cfg.buffer_capacity, cfg.num_envs, env.config.episode_length))
    else:
        image_shape = None
        buffer = make_buffer(cfg.buffer_capacity, cfg.agent.batch_size)
    agent = agent_for(cfg, env, controllers, image_shape)
    sample = buffer.sample
    if cfg.algo == "her":
        sample = her.make_her_sampler(cfg.buffer_capacity, cfg.agent.batch_size, cfg.num_envs,
                                      cfg.episode_length, goal_offset)
    demo = make_demos(cfg, env, controllers[0]) if cfg.algo == "ddpgfd" else None
    if demo is not None:  # the agent rows of a mixed batch: batch_size of them, demos appended
        agent_buffer = make_buffer(cfg.buffer_capacity, cfg.agent.batch_size)
    n_envs, n_collect, n_updates = cfg.num_envs, cfg.collect_steps, cfg.updates_per_iter
    a = cfg.agent
    horizon = env.config.episode_length  # of an evaluation episode, as in `evaluate`
    overlap = not image and (cfg.eval_overlap == "on" or (
        cfg.eval_overlap == "auto" and jax.default_backend() != "cpu"))
    # evaluations under way at once: each rides along for as many periods as an episode needs
    period_steps = cfg.iters_per_eval * n_collect
    slots = -(-horizon // period_steps) if overlap else 0

    def epsilon(env_steps: jax.Array) -> jax.Array:
        return jnp.maximum(a.epsilon_start - a.epsilon_decay * env_steps, 0.0)

    def init(key: jax.Array) -> TrainState:
        key, key_agent, key_env, key_demo = jax.random.split(key, 4)
        agent_state = agent.init(key_agent)
        env_state = jax.vmap(env.reset)(jax.random.split(key_env, n_envs))
        frames = jax.vmap(render_data)(env_state.data) if image else None
        example = Transition(
            obs=env_state.obs[0], action=jnp.zeros(env.act_dim), reward=env_state.reward[0],
            terminated=env_state.terminated[0], truncated=env_state.truncated[0],
            next_obs=env_state.obs[0], t=env_state.t[0],
            frames=frames[0] if image else None)
        zero = jnp.int32(0)
        demos = None if demo is None else demo.collect(key_demo, buffer.init(example))
        pending = None
        if overlap:  # placeholders until the first periods' actors are under test
            pending = jax.tree.map(lambda x: jnp.stack([x] * slots),
                                   idle_eval(agent_state.actor_params, key))
        return TrainState(agent=agent_state, replay=buffer.init(example), env_state=env_state,
                          demos=demos,
                          key=key, env_steps=zero, episodes=zero, successes=zero, evals=zero,
                          best_actor_params=agent_state.actor_params,
                          best_success=jnp.float32(-1.0), frames=frames, pending=pending)

    def start_eval(params, key, stats: PeriodStats, active) -> PendingEval:
        """The test episodes' initial states: those `evaluate(..., key, eval_episodes)` starts."""
        env_state = jax.vmap(env.reset)(jax.random.split(key, cfg.eval_episodes))
        return PendingEval(params=params, key=key, env_state=env_state,
                           tally=evaluation.start_tally(cfg.eval_episodes), stats=stats,
                           active=jnp.asarray(active))

    def idle_eval(params, key) -> PendingEval:
        zero, nil = jnp.int32(0), jnp.float32(0.0)
        return start_eval(params, jax.random.fold_in(key, 0xE7A1),
                          PeriodStats(zero, zero, zero, zero, nil, nil, nil), False)

    def eval_actions(p: PendingEval) -> jax.Array:
        return jax.vmap(agent.act, in_axes=(None, 0))(p.params, p.env_state.obs)

    def flat(tree, n: int):
        """Merges the two leading axes of every leaf (n: their product)."""
        return jax.tree.map(lambda x: x.reshape(n, *x.shape[2:]), tree)

    def split(tree, k: int, m: int):
        """[k * m, ...] -> [k, m, ...]."""
        return jax.tree.map(lambda x: x.reshape(k, m, *x.shape[1:]), tree)

    def pop_oldest(p: PendingEval, new: PendingEval) -> PendingEval:
        """Slot 0 leaves, the others move up one, and `new` takes the last slot."""
        return jax.tree.map(lambda x, n: jnp.concatenate([x[1:], n[None]]), p, new)

    def eval_reached(p: PendingEval, env_state) -> PendingEval:
        return p.replace(env_state=env_state,
                         tally=evaluation.advance(p.tally, env_state, horizon))

    def collect_step(ts: TrainState, _):
        key, key_act, key_reset = jax.random.split(ts.key, 3)
        eps = epsilon(ts.env_steps)
        actions, stored = jax.vmap(agent.explore, in_axes=(None, 0, None, 0, 0))(
            ts.agent, ts.env_state.obs, eps, jax.random.split(key_act, n_envs), ts.frames)
        if overlap:  # the test episodes step in the same batch as the training envs
            p, n_eval = ts.pending, slots * cfg.eval_episodes
            both = jax.tree.map(lambda x, y: jnp.concatenate([x, y]), ts.env_state,
                                flat(p.env_state, n_eval))
            eval_act = flat(jax.vmap(eval_actions)(p), n_eval)
            stepped = jax.vmap(env.step)(both, jnp.concatenate([actions, eval_act]))
            nxt = jax.tree.map(lambda x: x[:n_envs], stepped)
            reached = split(jax.tree.map(lambda x: x[n_envs:], stepped), slots,
                            cfg.eval_episodes)
            ts = ts.replace(pending=jax.vmap(eval_reached)(p, reached))
        else:
            nxt = jax.vmap(env.step)(ts.env_state, actions)
        done = nxt.terminated | nxt.truncated
        fresh = jax.vmap(env.reset)(jax.random.split(key_reset, n_envs))
        next_frames = fresh_frames = None
        if image:  # s_{t+1} and the fresh episodes' first states, in one batch
            both = jax.tree.map(lambda x, f: jnp.concatenate([x, f]), nxt.data, fresh.data)
            rendered = jax.vmap(render_data)(both)
            # the buffer keeps s_{t+1}'s frames where it truncated: the next slot shows the
            # next episode's start
            next_frames, fresh_frames = rendered[:n_envs], rendered[n_envs:]
        transition = Transition(obs=ts.env_state.obs, action=stored, reward=nxt.reward,
                                terminated=nxt.terminated, truncated=nxt.truncated,
                                next_obs=nxt.obs, t=ts.env_state.t, frames=ts.frames,
                                next_frames=next_frames)
        # Reset fully where an episode ended; the transition above keeps the true next state.

        def where_done(f, x):
            return jnp.where(done.reshape(-1, *([1] * (x.ndim - 1))), f, x)

        env_state = jax.tree.map(where_done, fresh, nxt)
        # the frames each env acts from next: s_{t+1}'s, or the fresh episode's where reset
        frames = where_done(fresh_frames, next_frames) if image else None
        ts = ts.replace(env_state=env_state, frames=frames, key=key,
                        env_steps=ts.env_steps + n_envs, episodes=ts.episodes + jnp.sum(done),
                        successes=ts.successes + jnp.sum(done & nxt.success))
        return ts, transition

    def update_step(carry, i):
        agent_state, replay, demos, key, active, actor_on = carry
        key, key_sample, key_demo = jax.random.split(key, 3)
        if demo is None:
            new_state, metrics = agent.update(agent_state, sample(replay, key_sample))
        else:  # every batch: demo_batch demo rows, then batch_size agent rows
            batch = jax.tree.map(lambda d, x: jnp.concatenate([d, x]),
                                 demo.buffer.sample(demos, key_demo),
                                 agent_buffer.sample(replay, key_sample))
            new_state, metrics = agent.update(agent_state, batch, demo.is_demo)
        ok = i < active  # the warm-up ramp: skipped steps leave the agent unchanged
        # critic burn-in: until actor_on, the actor and its target stay as they were
        actor_ok = ok & actor_on if a.actor_delay else ok

        def kept(name):
            mask = actor_ok if name in ACTOR_FIELDS else ok
            return jax.tree.map(lambda n, o: jnp.where(mask, n, o), getattr(new_state, name),
                                getattr(agent_state, name))

        agent_state = new_state.replace(**{f.name: kept(f.name)
                                           for f in dataclasses.fields(new_state)})
        return (agent_state, replay, demos, key, active, actor_on), (metrics, ok)

    def iteration(ts: TrainState, _):
        # COLLECT
        ts, transitions = jax.lax.scan(collect_step, ts, None, length=n_collect)
        flat = jax.tree.map(lambda x: x.reshape(n_collect * n_envs, *x.shape[2:]), transitions)
        replay = buffer.add(ts.replay, flat, ts.frames) if image else buffer.add(ts.replay, flat)
        # UPDATE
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
        """The period's training part: `iters_per_eval` iterations of collect + update."""
        ts, (metrics, ok) = jax.lax.scan(iteration, ts, None, length=cfg.iters_per_eval)
        return ts, {k: _masked_mean(v, ok) for k, v in metrics.items()}

    def score(actor_params, key: jax.Array) -> jax.Array:
        """Noise-free test of `eval_episodes` episodes -> [3] success, steps, misbehaviour sums."""
        m = evaluate(lambda *obs: agent.act(actor_params, *obs), env, key, cfg.eval_episodes,
                     render=render_data)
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

    def record_eval(ts: TrainState, stats: PeriodStats, params, sums: jax.Array
                    ) -> tuple[TrainState, PeriodRecord]:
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

    def record(ts: TrainState, metrics: dict, sums: jax.Array) -> tuple[TrainState, PeriodRecord]:
        """Keeps the best actor and writes the period's row of the learning curve."""
        return record_eval(ts, stats_of(ts, metrics), ts.agent.actor_params, sums)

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
        ts, rec = record_eval(ts, p.stats, p.params, sums)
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
        done, rec = record_eval(ts, p.stats, p.params,
                                evaluation.sums(evaluation.metrics_of(p.tally)))
        keep = lambda n, o: jnp.where(p.active, n, o)  # noqa: E731
        ts = ts.replace(evals=keep(done.evals, ts.evals), best_success=keep(done.best_success,
                                                                            ts.best_success),
                        best_actor_params=jax.tree.map(keep, done.best_actor_params,
                                                       ts.best_actor_params),
                        pending=ts.pending.replace(active=ts.pending.active.at[0].set(False)))
        new = start_eval(ts.agent.actor_params, eval_key(ts), stats_of(ts, metrics), True)
        return ts.replace(pending=pop_oldest(ts.pending, new)), rec

    def run_period(ts: TrainState) -> tuple[TrainState, PeriodRecord]:
        ts, metrics = learn(ts)
        return record(ts, metrics, score(ts.agent.actor_params, eval_key(ts)))

    def test_keys(ts: TrainState) -> jax.Array:
        """Keys of the final test's batches of `eval_episodes` (none is used by a period)."""
        base = jax.random.fold_in(ts.key, 1 << 30)
        return jax.random.split(base, cfg.test_episodes // cfg.eval_episodes)

    def test(ts: TrainState) -> TestRecord:
        sums = jnp.sum(jax.lax.map(lambda k: score(ts.best_actor_params, k), test_keys(ts)), axis=0)
        return test_record(ts, sums)

    def test_record(ts: TrainState, sums: jax.Array) -> TestRecord:
        return TestRecord(success=sums[0] / cfg.test_episodes,
                          mean_steps=sums[1] / jnp.maximum(sums[0], 1),
                          misbehaviour=sums[2] / cfg.test_episodes,
                          best_eval_success=ts.best_success,
                          train_success=ts.successes / jnp.maximum(ts.episodes, 1))

    def train(key: jax.Array) -> TrainOutput:
        ts = init(key)
        ts, curves = jax.lax.scan(lambda s, _: run_period(s), ts, None, length=cfg.num_evals)
        return TrainOutput(state=ts, curves=curves, test=test(ts))

    return Trainer(init=init, run_period=run_period, test=test, train=train, agent=agent,
                   learn=learn, score=score, eval_key=eval_key, record=record,
                   test_keys=test_keys, test_record=test_record, overlap=overlap,
                   eval_slots=slots, first_pending=first_pending if overlap else None,
                   learn_overlapped=learn_overlapped if overlap else None,
                   record_pending=record_pending if overlap else None)


def seed_keys(cfg: TrainConfig) -> jax.Array:
    """Keys of the run's seeds: seed i of a sweep is `cfg.seed + i`, as if run alone."""
    return jnp.stack([jax.random.key(cfg.seed + i) for i in range(cfg.seeds)])
