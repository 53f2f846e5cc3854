"""The DDPGwB agent's update and Mixed Q-control on fixed inputs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ddpgwb_jax.agent.registry import make_agent
from ddpgwb_jax.config import AgentConfig
from ddpgwb_jax.types import Transition

OBS, ACT, B = 3, 2, 32
BASES = [lambda o: jnp.array([0.5, -0.5]), lambda o: jnp.array([-0.2, 0.1])]


def batch(key) -> Transition:
    k1, k2, k3 = jax.random.split(key, 3)
    obs = jax.random.normal(k1, (B, OBS))
    return Transition(obs=obs, action=jax.random.uniform(k2, (B, ACT), minval=-1, maxval=1),
                      reward=(obs[:, 0] > 0).astype(jnp.float32),
                      terminated=obs[:, 0] > 0, truncated=jnp.zeros(B, bool),
                      next_obs=jax.random.normal(k3, (B, OBS)))


def test_updates_lower_the_critic_loss_and_move_targets_by_tau(key):
    agent = make_agent(AgentConfig(hidden=16, tau=0.25), OBS, ACT, BASES)
    state = agent.init(key)
    data = batch(jax.random.key(1))
    update = jax.jit(agent.update)
    new, first = update(state, data)
    for target, old, online in zip(jax.tree.leaves(new.target_critic_params),
                                   jax.tree.leaves(state.target_critic_params),
                                   jax.tree.leaves(new.critic_params), strict=True):
        np.testing.assert_allclose(target, 0.75 * old + 0.25 * online, rtol=1e-6, atol=1e-7)
    for _ in range(50):
        new, last = update(new, data)
    assert float(last["critic_loss"]) < 0.5 * float(first["critic_loss"])
    assert int(new.steps) == 51


def test_flat_opt_takes_the_same_steps_as_adam_per_leaf(key):
    data = batch(jax.random.key(1))
    starts, runs = [], []
    for flat in (False, True):
        agent = make_agent(AgentConfig(hidden=16, flat_opt=flat), OBS, ACT, BASES)
        state = agent.init(key)
        starts.append(state)
        update = jax.jit(agent.update)
        for _ in range(5):
            state, _ = update(state, data)
        runs.append(state)
    tree, flat = runs
    assert jax.tree.structure(flat.actor_opt_state) != jax.tree.structure(tree.actor_opt_state)
    start = starts[0]
    jax.tree.map(np.testing.assert_array_equal, (start.actor_params, start.critic_params),
                 (starts[1].actor_params, starts[1].critic_params))  # the same start for both
    moved = jax.tree.map(lambda a, b: float(jnp.max(jnp.abs(a - b))), tree.critic_params,
                         start.critic_params)
    assert min(jax.tree.leaves(moved)) > 1e-4  # five Adam steps of about 1e-3 each
    for a, b in zip(jax.tree.leaves((tree.actor_params, tree.critic_params)),
                    jax.tree.leaves((flat.actor_params, flat.critic_params)), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_explore_takes_a_base_action_with_probability_epsilon(key):
    agent = make_agent(AgentConfig(hidden=16, noise_std=0.0), OBS, ACT, BASES)
    state = agent.init(key)
    obs = jnp.ones(OBS)
    keys = jax.random.split(jax.random.key(2), 400)
    acts, stored = jax.vmap(agent.explore, in_axes=(None, None, None, 0))(state, obs, 1.0, keys)
    np.testing.assert_array_equal(acts, stored)
    members = [np.all(np.isclose(acts, jnp.asarray(b(obs))), axis=-1) for b in BASES]
    assert np.all(members[0] | members[1])
    assert 0.4 < members[0].mean() < 0.6  # a random member of the ensemble


@pytest.mark.parametrize("mixed_q", [True, False])
def test_greedy_action_is_the_critics_best_candidate(key, mixed_q):
    agent = make_agent(AgentConfig(hidden=16, noise_std=0.0, mixed_q=mixed_q), OBS, ACT, BASES)
    state = agent.init(key)
    obs = jnp.array([0.3, -1.0, 2.0])
    act, _ = agent.explore(state, obs, 0.0, jax.random.key(3))
    mu = agent.act(state.actor_params, obs)
    if not mixed_q:
        np.testing.assert_allclose(act, mu, rtol=1e-6)
        return
    from ddpgwb_jax.agent.networks import Critic

    candidates = jnp.stack([mu, *[b(obs) for b in BASES]])
    q = Critic(hidden=(16, 16)).apply(state.critic_params, jnp.broadcast_to(obs, (3, OBS)),
                                      candidates)
    np.testing.assert_allclose(act, candidates[jnp.argmax(q)], rtol=1e-6)


def test_noise_is_added_and_clipped(key):
    agent = make_agent(AgentConfig(hidden=16, noise_std=5.0), OBS, ACT, BASES)
    acts, _ = jax.vmap(agent.explore, in_axes=(None, None, None, 0))(
        agent.init(key), jnp.ones(OBS), 1.0, jax.random.split(key, 64))
    assert float(jnp.max(jnp.abs(acts))) == 1.0 and float(jnp.std(acts)) > 0.5


@pytest.mark.parametrize("base_bootstrap", [True, False])
def test_update_metrics_match_the_losses_computed_pass_by_pass(key, base_bootstrap):
    """The fused critic passes give the targets and losses of one pass per candidate action."""
    from ddpgwb_jax.agent import losses
    from ddpgwb_jax.agent.networks import Actor, Critic

    cfg = AgentConfig(hidden=16, base_bootstrap=base_bootstrap)
    agent = make_agent(cfg, OBS, ACT, BASES)
    state = agent.init(key)
    data = batch(jax.random.key(4))
    _, m = jax.jit(agent.update)(state, data)
    actor, critic = Actor(act_dim=ACT, hidden=(16, 16)), Critic(hidden=(16, 16))
    q_next = lambda a: critic.apply(state.target_critic_params, data.next_obs, a)  # noqa: E731
    best = q_next(actor.apply(state.target_actor_params, data.next_obs))
    for b in BASES if base_bootstrap else []:
        best = jnp.maximum(best, q_next(jnp.broadcast_to(b(None), (B, ACT))))
    target = data.reward + cfg.gamma * (1.0 - data.terminated) * best
    q = critic.apply(state.critic_params, data.obs, data.action)
    np.testing.assert_allclose(m["target"], jnp.mean(target), rtol=1e-5)
    np.testing.assert_allclose(m["critic_loss"], jnp.mean((q - target) ** 2), rtol=1e-4)
    # the actor step sees the critic after its own step: recompute that critic's Q-values
    new, _ = jax.jit(agent.update)(state, data)
    mu = actor.apply(state.actor_params, data.obs)
    q_fn = lambda a: critic.apply(new.critic_params, data.obs, a)  # noqa: E731
    base = jnp.stack([jnp.broadcast_to(b(None), (B, ACT)) for b in BASES], axis=1)
    q_base = jnp.stack([q_fn(base[:, k]) for k in range(len(BASES))], axis=1)
    loss, ref = losses.actor_loss(mu, q_fn(mu), base, q_base, cfg.bc_lambda)
    np.testing.assert_allclose(m["actor_loss"], loss, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(m["bc_mask"], ref["bc_mask"], rtol=1e-6)


@pytest.mark.slow
def test_obs_norm_feeds_both_networks_the_scaled_observation(key):
    centre, spread = jnp.array([1.0, -2.0, 0.5]), jnp.array([2.0, 0.5, 4.0])
    scaled = make_agent(AgentConfig(hidden=16, obs_norm=True), OBS, ACT, BASES,
                        obs_scale=(centre, spread))
    plain = make_agent(AgentConfig(hidden=16, obs_norm=False), OBS, ACT, BASES)
    state = scaled.init(key)
    data = batch(jax.random.key(5))
    z = lambda o: (o - centre) / spread  # noqa: E731
    np.testing.assert_allclose(scaled.act(state.actor_params, data.obs[0]),
                               plain.act(state.actor_params, z(data.obs[0])), rtol=1e-6)
    assert not np.allclose(scaled.act(state.actor_params, data.obs[0]),
                           plain.act(state.actor_params, data.obs[0]))
    # the update sees the same Q-values: bases are constants, so only the inputs move
    _, m_scaled = scaled.update(state, data)
    _, m_plain = plain.update(state, data._replace(obs=z(data.obs), next_obs=z(data.next_obs)))
    for k in ("critic_loss", "target", "actor_loss", "bc_mask"):
        np.testing.assert_allclose(m_scaled[k], m_plain[k], rtol=1e-5, atol=1e-7)
    # an env without a scale leaves the inputs as they are
    unscaled = make_agent(AgentConfig(hidden=16, obs_norm=True), OBS, ACT, BASES)
    np.testing.assert_array_equal(unscaled.act(state.actor_params, data.obs[0]),
                                  plain.act(state.actor_params, data.obs[0]))


def test_rel_features_feed_both_networks_the_observation_and_its_features(key):
    feats = lambda o: jnp.stack([o[..., 1] - o[..., 0], 2.0 * o[..., 2]], -1)  # noqa: E731
    extended = make_agent(AgentConfig(hidden=16, rel_features=True), OBS, ACT, BASES,
                          obs_features=feats)
    wide = make_agent(AgentConfig(hidden=16, rel_features=False), OBS + 2, ACT, BASES)
    state = extended.init(key)
    assert state.actor_params["params"]["Dense_0"]["kernel"].shape[0] == OBS + 2
    data = batch(jax.random.key(6))
    cat = lambda o: jnp.concatenate([o, feats(o)], -1)  # noqa: E731
    np.testing.assert_allclose(extended.act(state.actor_params, data.obs[0]),
                               wide.act(state.actor_params, cat(data.obs[0])), rtol=1e-6)
    _, m_ext = extended.update(state, data)
    _, m_wide = wide.update(state, data._replace(obs=cat(data.obs), next_obs=cat(data.next_obs)))
    for k in ("critic_loss", "target", "actor_loss", "bc_mask"):
        np.testing.assert_allclose(m_ext[k], m_wide[k], rtol=1e-5, atol=1e-7)
    # an env without features leaves them out
    assert make_agent(AgentConfig(hidden=16, rel_features=True), OBS, ACT, BASES).init(
        key).actor_params["params"]["Dense_0"]["kernel"].shape[0] == OBS
