"""Baselines in the same framework: Residual RL and DDPG w/ BC + Demo on the toy env."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ddpgwb_jax.agent.ddpgfd import make_demos
from ddpgwb_jax.agent.registry import make_agent
from ddpgwb_jax.config import AgentConfig
from ddpgwb_jax.training import make_train, seed_keys
from ddpgwb_jax.types import Transition
from tests.test_train import CFG, CONTROLLERS
from tests.toy_env import ToyEnv


def test_residual_with_a_zero_network_is_the_base_controller(key):
    base = lambda obs: jnp.tanh(obs[:2] * 3.0)  # noqa: E731
    agent = make_agent(AgentConfig(hidden=16, noise_std=0.0), 3, 2, [base], algo="residual")
    state = agent.init(key)
    zero = jax.tree.map(jnp.zeros_like, state.actor_params)
    state = state.replace(actor_params=zero)
    obs = jax.random.normal(jax.random.key(1), (32, 3))
    np.testing.assert_array_equal(jax.vmap(lambda o: agent.act(zero, o))(obs), jax.vmap(base)(obs))
    env_action, stored = jax.vmap(agent.explore, in_axes=(None, 0, None, 0))(
        state, obs, 1.0, jax.random.split(key, 32))
    np.testing.assert_array_equal(env_action, jax.vmap(base)(obs))  # epsilon plays no part
    np.testing.assert_array_equal(stored, 0.0)  # the critic learns the residual


def test_residual_starts_as_the_base_controller(key):
    """A freshly initialised residual network outputs zero, yet its gradients are not zero."""
    base = lambda obs: jnp.tanh(obs[:2] * 3.0)  # noqa: E731
    agent = make_agent(AgentConfig(hidden=16, noise_std=0.0), 3, 2, [base], algo="residual")
    state = agent.init(key)
    obs = jax.random.normal(jax.random.key(1), (32, 3))
    np.testing.assert_array_equal(jax.vmap(lambda o: agent.act(state.actor_params, o))(obs),
                                  jax.vmap(base)(obs))
    data = Transition(obs=obs, action=jnp.zeros((32, 2)), reward=jnp.ones(32),
                      terminated=jnp.ones(32, bool), truncated=jnp.zeros(32, bool), next_obs=obs)
    new, _ = agent.update(state, data)
    moved = jax.tree.map(lambda a, b: float(jnp.max(jnp.abs(a - b))), new.actor_params,
                         state.actor_params)
    assert max(jax.tree.leaves(moved)) > 0
    plain = make_agent(AgentConfig(hidden=16), 3, 2, [base], algo="ddpgfd").init(key)
    assert float(jnp.max(jnp.abs(jax.vmap(lambda o: agent.act(plain.actor_params, o))(obs)
                                 - jax.vmap(base)(obs)))) > 1e-3  # other algos: random start


def test_demos_are_whole_successful_episodes():
    cfg = dataclasses.replace(CFG, algo="ddpgfd", demo_episodes=5, demo_attempts=40,
                              demo_batch=8)
    env = ToyEnv()
    demos = make_demos(cfg, env, CONTROLLERS[0])
    trainer = make_train(cfg, env, CONTROLLERS)
    template = jax.eval_shape(trainer.init, jax.random.key(0)).replay
    template = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), template)
    d = jax.jit(demos.collect)(jax.random.key(3), template)
    n = int(d.size)
    rewards = np.asarray(d.data.reward)[:n]
    assert rewards.sum() == 5  # five episodes, each ends in its one success
    ends = np.flatnonzero(np.asarray(d.data.terminated)[:n])
    np.testing.assert_array_equal(ends, np.flatnonzero(rewards))
    assert ends[-1] == n - 1 and np.all(np.asarray(d.data.obs)[n:] == 0)
    # the demonstrations all come from starts x0 >= 0.25, the only ones the controller solves
    starts = np.asarray(d.data.obs)[np.r_[0, ends[:-1] + 1], 0]
    assert np.all(starts >= 0.25)
    # a batch is demo_batch demo rows followed by the agent's whole batch_size rows (SPEC §4)
    assert demos.batch_size == 8
    np.testing.assert_array_equal(demos.is_demo, np.arange(8 + cfg.agent.batch_size) < 8)


def test_default_demo_batch_appends_128_rows_to_256():
    from ddpgwb_jax.config import TrainConfig

    cfg = dataclasses.replace(TrainConfig(), algo="ddpgfd")
    demos = make_demos(cfg, ToyEnv(), CONTROLLERS[0])
    assert cfg.agent.batch_size == 256 and demos.batch_size == 128
    assert demos.is_demo.shape == (384,) and int(demos.is_demo.sum()) == 128


def test_demos_in_chunks_are_the_demos_of_one_batch():
    """Sequential chunks of attempts (the CPU default) keep the episodes and their order."""
    cfg = dataclasses.replace(CFG, algo="ddpgfd", demo_episodes=5, demo_attempts=40)
    env = ToyEnv()
    template = jax.eval_shape(make_train(cfg, env, CONTROLLERS).init, jax.random.key(0)).replay
    template = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), template)
    whole, chunked = (jax.jit(make_demos(cfg, env, CONTROLLERS[0], max_batch=b).collect)(
        jax.random.key(3), template) for b in (40, 8))
    assert float(np.asarray(whole.data.reward).sum()) == 5  # five whole episodes
    jax.tree.map(np.testing.assert_array_equal, whole, chunked)


@pytest.mark.parametrize("algo", ["ddpgfd", "residual"])
def test_each_algo_trains_on_the_toy_env(algo):
    cfg = dataclasses.replace(CFG, algo=algo, total_steps=800, demo_episodes=20,
                              demo_attempts=100)
    out = jax.jit(jax.vmap(make_train(cfg, ToyEnv(), CONTROLLERS).train))(seed_keys(cfg))
    assert np.all(np.isfinite(np.asarray(out.curves.critic_loss)))
    assert int(out.curves.updates[0, -1]) > 0
    if algo == "ddpgfd":
        assert float(out.curves.bc_mask[0, -1]) > 0  # demo rows are cloned where they win
        assert int(out.state.demos.size[0]) > 0
    else:
        assert float(out.curves.bc_mask[0, -1]) == 0  # residual RL clones nothing


def _her_buffer(num_envs=2, lengths=((5, 3), (4, 4))):
    """Interleaved episodes: env e's steps are num_envs slots apart, episode by episode.

    Object 0's position encodes (env, episode, step) so a goal tells where it came from.
    """
    from ddpgwb_jax.buffer import ReplayState
    from ddpgwb_jax.types import Transition

    per_env = []
    for e, eps in enumerate(lengths):
        rows = []
        for ep, n in enumerate(eps):
            for t in range(n):
                rows.append((e, ep, t, t == n - 1))
        per_env.append(rows)
    steps = min(len(r) for r in per_env)
    obs, nxt, ts, term = [], [], [], []
    for s in range(steps):
        for e in range(num_envs):
            env_i, ep, t, last = per_env[e][s]
            o = np.zeros(20, np.float32)
            o[8:11] = (env_i, ep, t)
            o[14:17] = (9.0, 9.0, 9.0)
            n = o.copy()
            n[8:11] = (env_i, ep, t + 1)  # the achieved goal after this step
            obs.append(o), nxt.append(n), ts.append(t), term.append(last)
    k = len(obs)
    data = Transition(obs=jnp.asarray(obs), action=jnp.zeros((k, 5)), reward=jnp.zeros(k),
                      terminated=jnp.zeros(k, bool), truncated=jnp.asarray(term),
                      next_obs=jnp.asarray(nxt), t=jnp.asarray(ts, jnp.int32))
    return ReplayState(data=data, ptr=jnp.int32(0), size=jnp.int32(k)), k


def test_her_goals_come_from_the_same_episodes_future_with_the_right_reward():
    from ddpgwb_jax.agent import her

    replay, capacity = _her_buffer()
    sample = jax.jit(her.make_her_sampler(capacity, 512, 2, 6, (0.0, 0.0, 0.0), future_p=0.8))
    b = sample(replay, jax.random.key(0))
    obs, goal = np.asarray(b.obs[:, :20]), np.asarray(b.obs[:, 20:])
    desired = obs[:, 14:17]
    relabelled = np.any(goal != desired, axis=1)
    assert 0.2 < relabelled.mean() < 0.8  # at most future_p; fewer where no future is left
    src = obs[relabelled, 8:11]
    g = goal[relabelled]
    assert np.all(g[:, 0] == src[:, 0]) and np.all(g[:, 1] == src[:, 1])  # same env, episode
    assert np.all(g[:, 2] >= src[:, 2] + 1)  # a later achieved position (future)
    achieved_next = np.asarray(b.next_obs[:, 8:11])
    np.testing.assert_array_equal(np.asarray(b.reward),
                                  np.all(np.isclose(achieved_next, goal), axis=1))
    np.testing.assert_array_equal(np.asarray(b.terminated), np.asarray(b.reward) > 0)
    np.testing.assert_array_equal(np.asarray(b.next_obs[:, 20:]), goal)


def test_her_agent_updates_on_relabelled_batches(key):
    from ddpgwb_jax.agent import her

    replay, capacity = _her_buffer()
    sample = her.make_her_sampler(capacity, 64, 2, 6, her.goal_offset("stacking"))
    agent = make_agent(AgentConfig(hidden=16), 20, 5, [lambda o: jnp.zeros(5)], algo="her",
                       task="stacking")
    state = agent.init(key)
    state, metrics = jax.jit(agent.update)(state, sample(replay, key))
    assert np.isfinite(float(metrics["critic_loss"])) and float(metrics["bc_mask"]) == 0
    action, stored = agent.explore(state, jnp.ones(20), 1.0, key)  # plain DDPG exploration
    assert action.shape == (5,) and np.array_equal(action, stored)


def test_actor_delay_trains_the_critic_alone_first(key):
    """agent.actor_delay (critic burn-in): until that many env steps the actor and its target
    keep their initial values while the critic learns; afterwards the actor learns too."""
    cfg = dataclasses.replace(CFG, algo="residual",
                              agent=dataclasses.replace(CFG.agent, actor_delay=440))
    trainer = make_train(cfg, ToyEnv(), CONTROLLERS)  # periods of 400 env steps
    learn = jax.jit(trainer.learn)
    ts0 = jax.jit(trainer.init)(key)
    ts1, _ = learn(ts0)
    ts2, _ = learn(ts1)

    def same(a, b):
        return all(np.array_equal(x, y)
                   for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))

    assert int(ts1.agent.steps) > 0
    assert same(ts1.agent.actor_params, ts0.agent.actor_params)
    assert same(ts1.agent.target_actor_params, ts0.agent.target_actor_params)
    assert not same(ts1.agent.critic_params, ts0.agent.critic_params)
    assert not same(ts2.agent.actor_params, ts1.agent.actor_params)


def test_residual_scale_scales_the_correction_not_the_noise(key):
    """agent.residual_scale c: act = clip(b + c mu); explore stores r = clip(mu + noise / c) and
    executes clip(b + c r), so the executed noise keeps its size."""
    base = lambda obs: 0.3 * jnp.tanh(obs[:2])  # noqa: E731
    cfg = AgentConfig(hidden=16, noise_std=0.1, residual_scale=0.25)
    agent = make_agent(cfg, 3, 2, [base], algo="residual")
    plain = make_agent(AgentConfig(hidden=16), 3, 2, [base], algo="ddpgfd")
    params = plain.init(key).actor_params  # a non-zero network of the same shape
    obs = jax.random.normal(jax.random.key(1), (64, 3))
    mu = jax.vmap(lambda o: plain.act(params, o))(obs)
    b = jax.vmap(base)(obs)
    np.testing.assert_allclose(jax.vmap(lambda o: agent.act(params, o))(obs),
                               np.clip(b + 0.25 * mu, -1, 1), atol=1e-6)
    state = agent.init(key).replace(actor_params=params)
    keys = jax.random.split(key, 64)
    executed, stored = jax.vmap(agent.explore, in_axes=(None, 0, None, 0))(state, obs, 0.0, keys)
    np.testing.assert_allclose(executed, np.clip(b + 0.25 * stored, -1, 1), atol=1e-6)
    noise = np.asarray(executed - (b + 0.25 * mu))  # no clipping at these sizes
    assert 0.07 < noise.std() < 0.13


def test_the_residual_penalty_keeps_the_correction_small(key):
    """With the mean squared residual in its loss the actor's correction stays smaller."""
    base = lambda obs: jnp.tanh(obs[:2] * 3.0)  # noqa: E731
    obs = jax.random.normal(jax.random.key(1), (64, 3))
    data = Transition(obs=obs, action=jax.random.uniform(jax.random.key(2), (64, 2), minval=-1),
                      reward=(obs[:, 0] > 0).astype(jnp.float32), terminated=obs[:, 1] > 0,
                      truncated=jnp.zeros(64, bool), next_obs=jnp.roll(obs, 1, axis=0))

    def correction(l2: float) -> float:
        agent = make_agent(AgentConfig(hidden=16, noise_std=0.0, residual_l2=l2), 3, 2, [base],
                           algo="residual")
        state = agent.init(key)
        step = jax.jit(agent.update)
        for _ in range(200):
            state, _ = step(state, data)
        acts = jax.vmap(lambda o: agent.act(state.actor_params, o))(obs)
        return float(jnp.mean(jnp.abs(acts - jax.vmap(base)(obs))))

    free, held = correction(0.0), correction(1.0)
    assert free > 0.05  # 200 Adam steps move a free residual far
    assert held < 0.5 * free
