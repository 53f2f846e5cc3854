"""What every algorithm shares: the agent's state and functions, its networks, the DDPG update.

An algorithm module (`ddpgwb`, `ddpgfd`, `residual`, `her` beside this one) defines
`ALGORITHM = Algorithm(make_agent, make_batches)` and is named in `registry.ALGORITHMS`:
- `make_agent(cfg, spec) -> Agent(init, explore, act, update)` builds its pure functions from
  `make_nets` (actor, critic, optimisers over the observation) and `make_update` (one critic
  step on a bootstrap target, one actor step on the Q-filtered BC loss, Polyak targets);
- `make_batches(train_cfg, env, controllers, buffer) -> Batches`, or None for uniform replay:
  its own batch sampler and any data it collects before training (DDPGfD's demos).
"""

from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import optax
from flax import struct

from ddpgwb_jax.agent import losses
from ddpgwb_jax.agent.networks import Actor, Critic, ImageActor
from ddpgwb_jax.config import AgentConfig
from ddpgwb_jax.types import Transition


@struct.dataclass
class AgentState:
    """Online and target parameters with their optimiser states."""

    actor_params: object
    critic_params: object
    target_actor_params: object
    target_critic_params: object
    actor_opt_state: object
    critic_opt_state: object
    steps: jax.Array  # [] int32 gradient steps taken


# The fields of AgentState that belong to the actor (what a critic burn-in holds still)
ACTOR_FIELDS = ("actor_params", "target_actor_params", "actor_opt_state")


class Agent(NamedTuple):
    """The agent's pure functions (bound to one config and set of base controllers)."""

    init: Callable[[jax.Array], AgentState]
    # (state, obs, epsilon, key[, frames]) -> (action for the env, action to store)
    explore: Callable[..., tuple[jax.Array, jax.Array]]
    act: Callable[..., jax.Array]  # (actor_params, obs[, frames]): noise-free policy
    update: Callable[..., tuple[AgentState, dict]]  # (state, batch, is_demo=None)
    # (critic_params, obs [..., obs_dim], action [..., A]) -> Q [...]: the critic, for probes
    # (None where the critic's input is not the observation, as HER's goal-conditioned one)
    q: Callable[..., jax.Array] | None = None


class AgentSpec(NamedTuple):
    """What an agent is built over: the env's sizes and input scaling, its base controllers."""

    obs_dim: int
    act_dim: int
    controllers: Sequence[Callable[[jax.Array], jax.Array]]  # K >= 1: obs -> action
    task: str | None = None  # the task's name (HER reads its goal by it)
    # image policies: (views, height, width, 3) of the uint8 frames the actor sees (with the
    # proprioception at the head of obs); the critic and the base controllers keep the state
    image_shape: tuple[int, ...] | None = None
    obs_scale: tuple | None = None  # (centre, spread) [obs_dim] each, for cfg.obs_norm
    # for cfg.rel_features: [..., obs_dim] -> [..., F] inputs appended after the scaled obs
    obs_features: Callable[[jax.Array], jax.Array] | None = None


class Batches(NamedTuple):
    """An algorithm's own batches: data collected before training and the batch sampler."""

    # (key, replay template) -> the algorithm's data (TrainState.demos), collected once
    init: Callable[[jax.Array, object], object]
    # (replay, data, key, data key) -> (batch, is_demo [B] bool or None)
    sample: Callable[..., tuple[Transition, jax.Array | None]]


class Algorithm(NamedTuple):
    """An algorithm as the trainer and the policy loaders see it."""

    make_agent: Callable[[AgentConfig, AgentSpec], Agent]
    make_batches: Callable[..., Batches] | None = None  # None: uniform replay, no own data


class Nets(NamedTuple):
    """The networks of an agent over its input (the observation, or it with HER's goal)."""

    pi: Callable  # (actor_params, net_obs, frames or None) -> mu [..., A]
    q_value: Callable  # (critic_params, net_obs, action) -> Q [...]
    init: Callable[[jax.Array], AgentState]
    actor_opt: optax.GradientTransformation
    critic_opt: optax.GradientTransformation
    base_actions: Callable  # obs [..., obs_dim] -> [..., K, A]
    net_obs_dim: int


def make_nets(cfg: AgentConfig, spec: AgentSpec, *, zero_output: bool = False,
              appended: slice | None = None) -> Nets:
    """Actor, critic and optimisers of the paper (SPEC §3) over the network input.

    Args:
      cfg: learner settings.
      spec: the env's sizes, scaling and base controllers.
      zero_output: the actor's output layer starts at zero (a residual starts at the base).
      appended: the network input is the observation with this many more entries appended,
        scaled like the observation's entries in this slice (HER's goal: object 0's position).
        None: the observation itself.
    """
    obs_dim, act_dim, controllers = spec.obs_dim, spec.act_dim, spec.controllers
    net_obs_dim = obs_dim + (0 if appended is None else appended.stop - appended.start)
    # What the state networks see: the (scaled) input, then the env's offset features.
    if cfg.obs_norm and spec.obs_scale is not None:
        centre, spread = (jnp.asarray(x, jnp.float32) for x in spec.obs_scale)
        if appended is not None:
            centre, spread = (jnp.concatenate([x, x[appended]]) for x in (centre, spread))

        def norm(net_obs):
            return (net_obs - centre) / spread
    else:
        def norm(net_obs):
            return net_obs
    if cfg.rel_features and spec.obs_features is not None:
        def net_input(net_obs):
            return jnp.concatenate([norm(net_obs), spec.obs_features(net_obs[..., :obs_dim])],
                                   -1)
    else:
        net_input = norm
    hidden = (cfg.hidden, cfg.hidden)
    if spec.image_shape is None:
        actor = Actor(act_dim=act_dim, hidden=hidden, zero_output=zero_output,
                      dtype=cfg.net_dtype)
    else:
        actor = ImageActor(act_dim=act_dim, hidden=hidden, dtype=cfg.image_dtype,
                           conv_impl=cfg.conv_impl)
    critic = Critic(hidden=hidden, dtype=cfg.net_dtype)

    def pi(actor_params, net_obs: jax.Array, frames: jax.Array | None) -> jax.Array:
        if spec.image_shape is None:
            return actor.apply(actor_params, net_input(net_obs))
        return actor.apply(actor_params, frames, net_obs)

    def q_value(critic_params, net_obs: jax.Array, action: jax.Array) -> jax.Array:
        return critic.apply(critic_params, net_input(net_obs), action)

    def adam(lr: float) -> optax.GradientTransformation:
        return optax.flatten(optax.adam(lr)) if cfg.flat_opt else optax.adam(lr)

    actor_opt, critic_opt = adam(cfg.actor_lr), adam(cfg.critic_lr)

    def base_actions(obs: jax.Array) -> jax.Array:
        flat = obs.reshape(-1, obs_dim)
        acts = jnp.stack([jax.vmap(c)(flat) for c in controllers], axis=1)
        return acts.reshape(*obs.shape[:-1], len(controllers), act_dim)

    def init(key: jax.Array) -> AgentState:
        key_actor, key_critic = jax.random.split(key)
        obs, act = jnp.zeros((net_obs_dim,)), jnp.zeros((act_dim,))
        if spec.image_shape is None:
            actor_params = actor.init(key_actor, net_input(obs))
        else:
            actor_params = actor.init(key_actor, jnp.zeros(spec.image_shape, jnp.uint8), obs)
        critic_params = critic.init(key_critic, net_input(obs), act)
        return AgentState(actor_params, critic_params, actor_params, critic_params,
                          actor_opt.init(actor_params), critic_opt.init(critic_params),
                          jnp.int32(0))

    return Nets(pi, q_value, init, actor_opt, critic_opt, base_actions, net_obs_dim)


def exploration_keys(key: jax.Array, noise_std: float, act_dim: int):
    """(mixing key, member key, Gaussian noise [act_dim]): every algorithm splits alike."""
    key_mix, key_member, key_noise = jax.random.split(key, 3)
    return key_mix, key_member, noise_std * jax.random.normal(key_noise, (act_dim,))


def ddpg_explore(cfg: AgentConfig, nets: Nets, act_dim: int,
                 policy_input: Callable = lambda obs: obs) -> Callable:
    """Plain DDPG exploration: `explore(state, obs, epsilon, key[, frames])`.

    It executes and stores clip(mu(s) + noise); epsilon plays no part.
    """

    def explore(state: AgentState, obs: jax.Array, epsilon: jax.Array, key: jax.Array,
                frames: jax.Array | None = None):
        del epsilon
        _, _, noise = exploration_keys(key, cfg.noise_std, act_dim)
        action = jnp.clip(nets.pi(state.actor_params, policy_input(obs), frames) + noise, -1, 1)
        return action, action

    return explore


def stored_action_guides(batch: Transition, is_demo: jax.Array | None):
    """Guides of algorithms without base actions: the stored action, cloned on demos only."""
    allowed = jnp.zeros(batch.obs.shape[0], bool) if is_demo is None else is_demo
    return batch.action[:, None], batch.action[:, None], allowed


def make_update(cfg: AgentConfig, nets: Nets, guides: Callable, *, base_targets: bool,
                bc: bool = True, action_l2: float = 0.0) -> Callable:
    """`update(state, batch, is_demo=None) -> (state, metrics)`: one critic, one actor step.

    Args:
      cfg: learner settings (gamma, tau, lambda and the ablation switches).
      nets: the agent's networks.
      guides: `(batch, is_demo) -> (guides at s [B, K, A], at s' [B, K, A], allowed [B])`:
        the actions the Q-filtered BC term may clone (at rows `allowed`) and, with
        `base_targets`, those the critic target bootstraps from.
      base_targets: the critic target maxes over the guides at s' (Eq. 3 / 7, with
        cfg.base_bootstrap); else the plain DDPG target.
      bc: the actor loss has the Q-filtered BC term (with cfg.bc_filter).
      action_l2: weight of the mean squared actor output against the mean Q in the actor loss
        (`losses.actor_loss`; Residual RL's penalty on its correction).
    """
    pi, q_value, d = nets.pi, nets.q_value, nets.net_obs_dim

    def critic_loss_fn(critic_params, state: AgentState, batch: Transition, guide_t):
        q_tm1 = q_value(critic_params, batch.obs, batch.action)
        next_actor = state.target_actor_params if cfg.target_actor else state.actor_params
        a_t = pi(next_actor, batch.next_obs, batch.next_frames)
        if base_targets:  # one target-critic pass over mu'(s') and the K base actions
            candidates = jnp.concatenate([a_t[:, None], guide_t], axis=1)  # [B, K + 1, A]
            next_obs_k = jnp.broadcast_to(batch.next_obs[:, None], (*candidates.shape[:2], d))
            q_t = q_value(state.target_critic_params, next_obs_k, candidates)
            q_t_actor, q_t_base = q_t[:, 0], q_t[:, 1:]
        else:  # plain DDPG target: no critic pass over base actions
            q_t_actor = q_value(state.target_critic_params, batch.next_obs, a_t)
            q_t_base = jnp.zeros(guide_t.shape[:2])
        target = jax.vmap(losses.bootstrap_target, in_axes=(0, 0, 0, 0, None, None))(
            batch.reward, batch.terminated, q_t_actor, q_t_base, cfg.gamma,
            cfg.base_bootstrap and base_targets)
        loss = losses.critic_loss(q_tm1, target)
        return loss, {"critic_loss": loss, "q": jnp.mean(q_tm1), "target": jnp.mean(target)}

    def actor_loss_fn(actor_params, critic_params, obs, frames, guide, allowed):
        a = pi(actor_params, obs, frames)
        q_a = q_value(critic_params, obs, a)  # [B], differentiated through mu(s)
        # The guide actions are constants: their critic pass is separate, so the backward pass
        # runs over the B rows of mu(s) only, not over all B * (K + 1) candidates.
        guide = jax.lax.stop_gradient(guide)
        q_g = q_value(critic_params, jnp.broadcast_to(obs[:, None], (*guide.shape[:2], d)),
                      guide)
        q_g = jnp.where(allowed[:, None], q_g, -jnp.inf)  # other rows never beat mu(s)
        loss, metrics = losses.actor_loss(a, q_a, guide, q_g, cfg.bc_lambda,
                                          cfg.bc_filter and bc, action_l2)
        return loss, {**metrics, "actor_loss": loss}

    def update(state: AgentState, batch: Transition, is_demo: jax.Array | None = None):
        guide_tm1, guide_t, allowed = guides(batch, is_demo)
        (_, c_metrics), c_grads = jax.value_and_grad(critic_loss_fn, has_aux=True)(
            state.critic_params, state, batch, guide_t)
        c_updates, critic_opt_state = nets.critic_opt.update(c_grads, state.critic_opt_state)
        critic_params = optax.apply_updates(state.critic_params, c_updates)
        (_, a_metrics), a_grads = jax.value_and_grad(actor_loss_fn, has_aux=True)(
            state.actor_params, critic_params, batch.obs, batch.frames, guide_tm1, allowed)
        a_updates, actor_opt_state = nets.actor_opt.update(a_grads, state.actor_opt_state)
        actor_params = optax.apply_updates(state.actor_params, a_updates)
        polyak = lambda new, old: optax.incremental_update(new, old, cfg.tau)  # noqa: E731
        new_state = AgentState(
            actor_params=actor_params, critic_params=critic_params,
            target_actor_params=polyak(actor_params, state.target_actor_params),
            target_critic_params=polyak(critic_params, state.target_critic_params),
            actor_opt_state=actor_opt_state, critic_opt_state=critic_opt_state,
            steps=state.steps + 1)
        return new_state, {**c_metrics, **a_metrics}

    return update
