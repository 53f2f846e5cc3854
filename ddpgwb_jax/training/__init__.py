"""The whole training run as pure functions: `make_train(cfg) -> Trainer`.

One *iteration* steps every env of a seed `collect_steps` times with the agent's exploration,
stores the transitions in the device replay buffer, then takes `updates_per_iter` gradient
steps, all in `lax.scan` (`collect.py`, `update.py`). One *evaluation period* is
`iters_per_eval` iterations followed by a noise-free test of `eval_episodes` episodes (SPEC §5:
every 30 training episodes, 100 test episodes); the best actor so far is kept (`scoring.py`).
`Trainer.train(key)` runs every period and the final test of the best actor in one function;
the host loop (`ddpgwb_jax.runner`) calls the pieces itself so that it can report progress and
write checkpoints between periods. With `eval_overlap` it runs `learn_overlapped` instead
(`overlap.py`): each period's collecting also steps the test episodes of earlier periods.
Every function is for one seed: the caller vmaps over seeds, and nothing reduces across them.
"""

from typing import Callable, Sequence

import jax
import jax.numpy as jnp

from ddpgwb_jax.agent import registry
from ddpgwb_jax.agent.core import Agent, Batches
from ddpgwb_jax.buffer import make_buffer
from ddpgwb_jax.config import TrainConfig
from ddpgwb_jax.frame_buffer import last_capacity_for, make_frame_buffer
from ddpgwb_jax.render import make_renderer, pose_renderers
from ddpgwb_jax.training.collect import make_collect_step
from ddpgwb_jax.training.overlap import eval_slots, idle_slots, make_overlap
from ddpgwb_jax.training.records import (
    PendingEval,
    PeriodRecord,
    PeriodStats,
    TestRecord,
    Trainer,
    TrainOutput,
    TrainState,
)
from ddpgwb_jax.training.scoring import make_scoring
from ddpgwb_jax.training.update import make_learn
from ddpgwb_jax.types import Transition

__all__ = ["PendingEval", "PeriodRecord", "PeriodStats", "TestRecord", "TrainOutput",
           "TrainState", "Trainer", "agent_for", "batches_for", "make_env_and_controllers",
           "make_train", "seed_keys"]

def make_env_and_controllers(cfg: TrainConfig):
    """The task's env (with the run's episode length) and its K base controllers."""
    from ddpgwb_jax.controllers import make_controller
    from ddpgwb_jax.envs import EnvConfig, make_env

    env = make_env(cfg.task, EnvConfig.of_run(cfg, cfg.episode_length))
    return env, [make_controller(cfg.task, v) for v in cfg.agent.controllers]

def agent_for(cfg: TrainConfig, env, controllers: Sequence[Callable],
              image_shape: tuple[int, ...] | None = None) -> Agent:
    """The run's agent: its algo's networks over the env's observation.

    The trainer and the loaders of finished runs build it here alike.
    """
    return registry.make_agent(cfg.agent, env.obs_dim, env.act_dim, controllers, cfg.algo,
                               task=cfg.task, image_shape=image_shape,
                               obs_scale=getattr(env, "obs_scale", None),
                               obs_features=getattr(env, "obs_features", None))

def batches_for(cfg: TrainConfig, env, controllers: Sequence[Callable], buffer) -> Batches:
    """The run's batches: its algo's own (with any data it collects first), or uniform replay."""
    make_batches = registry.load(cfg.algo).make_batches
    if make_batches is not None:
        return make_batches(cfg, env, controllers, buffer)
    return Batches(init=lambda key, template: None,
                   sample=lambda replay, data, key, key_data: (buffer.sample(replay, key), None))

def _buffer(cfg: TrainConfig, env):
    """The replay buffer (of frames too for image policies), its renderers and frame shape.

    Returns (buffer, render_state, render_qpos, image_shape); the renderers are None for state
    policies (see `ddpgwb_jax.render.pose_renderers`).
    """
    if cfg.obs != "image":
        return make_buffer(cfg.buffer_capacity, cfg.agent.batch_size), None, None, None
    renderer = make_renderer(env.mj_model, height=cfg.image_size, width=cfg.image_size)
    image_shape = (len(renderer.cameras), cfg.image_size, cfg.image_size, 3)
    buffer = make_frame_buffer(
        cfg.buffer_capacity, cfg.agent.batch_size, cfg.num_envs,
        last_capacity_for(cfg.buffer_capacity, cfg.num_envs, env.config.episode_length))
    return (buffer, *pose_renderers(renderer, env.mjx_model), image_shape)


# Frames rendered at once when a resumed image run renders its buffer again
RERENDER_BATCH = 256


def render_in_batches(render_qpos: Callable, qpos: jax.Array, batch: int) -> jax.Array:
    """`render_qpos` of every row of `qpos` [n, nq], `batch` rows at a time: frames [n, ...].

    The frames are written into their own array by a loop that updates it in place, so the
    peak memory is the frames and one batch's work, also vmapped over seeds. (A `lax.map`
    stacks its batches along a new leading axis; vmapped, moving the seed axis back in front
    copied every frame once more: 99 GiB for the paper's 5-seed image run, over an H100's 80.)
    """
    n = qpos.shape[0]
    size = min(batch, n)
    full, rest = divmod(n, size)
    one = jax.eval_shape(render_qpos, qpos[0])

    def step(i, out):
        rows = jax.lax.dynamic_slice_in_dim(qpos, i * size, size)
        return jax.lax.dynamic_update_slice_in_dim(out, jax.vmap(render_qpos)(rows), i * size, 0)

    out = jax.lax.fori_loop(0, full, step, jnp.zeros((n, *one.shape), one.dtype))
    if rest:
        out = out.at[full * size:].set(jax.vmap(render_qpos)(qpos[full * size:]))
    return out


def frame_codec(render_qpos: Callable, rerender_batch: int = RERENDER_BATCH):
    """(strip, restore): an image run's state without its frames, and the frames rendered back.

    Every frame of a state (the envs' current ones, the buffer's, its last-frame ring) is
    `render_qpos` of a qpos the state keeps, so a checkpoint can leave the frames out: `strip`
    puts a uint8 scalar in their place, `restore` renders them again from the kept qpos (in
    batches of `rerender_batch`). `restore(strip(ts))` equals `ts` wherever a frame is read.
    """
    nil = jnp.zeros((), jnp.uint8)

    def strip(ts: TrainState) -> TrainState:
        fb = ts.replay
        data = fb.replay.data._replace(frames=nil)
        return ts.replace(frames=nil, replay=fb.replace(
            head=nil, last=nil, replay=fb.replay.replace(data=data)))

    def frames_of(qpos: jax.Array) -> jax.Array:
        return render_in_batches(render_qpos, qpos, rerender_batch)

    def restore(ts: TrainState) -> TrainState:
        fb = ts.replay
        frames = frames_of(ts.env_state.data.qpos)  # also the buffer's head (its last add)
        data = fb.replay.data._replace(frames=frames_of(fb.replay.data.qpos))
        return ts.replace(frames=frames, replay=fb.replace(
            head=frames, last=frames_of(fb.last_qpos), replay=fb.replay.replace(data=data)))

    return strip, restore

def make_init(cfg: TrainConfig, env, agent: Agent, buffer, batches: Batches,
              render: Callable | None, slots: int) -> Callable:
    """`init(key) -> TrainState`: fresh agent, envs, empty replay and the algo's own data."""
    image, n_envs = render is not None, cfg.num_envs

    def init(key: jax.Array) -> TrainState:
        key, key_agent, key_env, key_demo = jax.random.split(key, 4)
        agent_state = agent.init(key_agent)
        env_state = jax.vmap(env.reset)(jax.random.split(key_env, n_envs))
        frames = jax.vmap(render)(env_state.data) if image else None
        example = Transition(
            obs=env_state.obs[0], action=jnp.zeros(env.act_dim), reward=env_state.reward[0],
            terminated=env_state.terminated[0], truncated=env_state.truncated[0],
            next_obs=env_state.obs[0], t=env_state.t[0],
            frames=frames[0] if image else None,
            qpos=env_state.data.qpos[0] if image else None,
            next_qpos=env_state.data.qpos[0] if image else None)
        zero = jnp.int32(0)
        demos = batches.init(key_demo, buffer.init(example))
        pending = idle_slots(cfg, env, agent_state.actor_params, key, slots) if slots else None
        return TrainState(agent=agent_state, replay=buffer.init(example), env_state=env_state,
                          demos=demos,
                          key=key, env_steps=zero, episodes=zero, successes=zero, evals=zero,
                          best_actor_params=agent_state.actor_params,
                          best_success=jnp.float32(-1.0), frames=frames, pending=pending)

    return init

def make_train(cfg: TrainConfig, env=None,
               controllers: Sequence[Callable] | None = None) -> Trainer:
    """Builds the run's pure functions.

    Args:
      cfg: the run's config.
      env: an env with `reset`, `step`, `obs_dim`, `act_dim` and `config.episode_length`;
        defaults to the config's task.
      controllers: the base controllers; default to the config's `agent.controllers` of the task.

    Returns:
      Trainer(init, run_period, test, train, agent, ...).
    """
    if env is None:
        env, default_controllers = make_env_and_controllers(cfg)
        controllers = default_controllers if controllers is None else controllers
    buffer, render, render_qpos, image_shape = _buffer(cfg, env)
    agent = agent_for(cfg, env, controllers, image_shape)
    batches = batches_for(cfg, env, controllers, buffer)
    a = cfg.agent
    overlap = image_shape is None and (cfg.eval_overlap == "on" or (
        cfg.eval_overlap == "auto" and jax.default_backend() != "cpu"))
    slots = eval_slots(cfg, env.config.episode_length) if overlap else 0

    def epsilon(env_steps: jax.Array) -> jax.Array:
        return jnp.maximum(a.epsilon_start - a.epsilon_decay * env_steps, 0.0)

    collect_step = make_collect_step(cfg, env, agent, epsilon, render, slots)
    learn = make_learn(cfg, agent, buffer, batches, collect_step, image_shape is not None)
    s = make_scoring(cfg, env, agent, epsilon, render)
    init = make_init(cfg, env, agent, buffer, batches, render, slots)
    o = make_overlap(cfg, env, learn, s) if overlap else None

    def run_period(ts: TrainState) -> tuple[TrainState, PeriodRecord]:
        ts, metrics = learn(ts)
        return s.record(ts, metrics, s.score(ts.agent.actor_params, s.eval_key(ts)))

    def train(key: jax.Array) -> TrainOutput:
        ts = init(key)
        ts, curves = jax.lax.scan(lambda st, _: run_period(st), ts, None, length=cfg.num_evals)
        return TrainOutput(state=ts, curves=curves, test=s.test(ts))

    strip, restore = frame_codec(render_qpos) if render_qpos is not None else (None, None)
    return Trainer(init=init, run_period=run_period, test=s.test, train=train, agent=agent,
                   learn=learn, score=s.score, eval_key=s.eval_key, record=s.record,
                   test_keys=s.test_keys, test_record=s.test_record, overlap=overlap,
                   eval_slots=slots, first_pending=o and o.first_pending,
                   learn_overlapped=o and o.learn_overlapped,
                   record_pending=o and o.record_pending, strip_frames=strip,
                   restore_frames=restore)

def seed_keys(cfg: TrainConfig) -> jax.Array:
    """Keys of the run's seeds: seed i of a sweep is `cfg.seed + i`, as if run alone."""
    return jnp.stack([jax.random.key(cfg.seed + i) for i in range(cfg.seeds)])

