"""The DDPGwB agent (paper §III, Alg. 1) and its baselines as pure functions over `AgentState`.

`make_agent` binds the networks, optimisers and the K base controllers once and returns
`Agent(init, explore, act, update)`. For `algo="ddpgwb"`:
- `explore`: Mixed Q-control (Eq. 1 / 5): with probability epsilon a random one of the K base
  actions, otherwise the critic's best of {mu(s)} and the base actions; plus Gaussian noise.
- `update`: one critic step on the base-controller bootstrap target (Eq. 3 / 7), one actor step
  on the Q-filtered BC loss (Eq. 4 / 8), Polyak averaging of both targets.
Base actions at s and s' are recomputed from the replayed observations by the pure controllers.

The baselines (SPEC §4) share the networks and losses:
- `ddpgfd` (Nair et al. 2018): plain DDPG exploration and target; the Q-filtered BC term pulls
  mu(s) towards the demonstrated action, on demo transitions only (`update`'s `is_demo`).
- `residual` (Johannink et al. 2019): the env executes clip(b(s) + c (mu(s) + noise / c)), c the
  residual scale (`residual_scale`, 1 by default); the critic and actor learn the residual by
  plain DDPG; no bootstrap or BC from the base. The residual network's output layer starts at
  zero, so training starts from the base controller.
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
    # (state, obs, epsilon, key) -> (action for the env, action to store for the critic)
    explore: Callable[[AgentState, jax.Array, jax.Array, jax.Array], tuple[jax.Array, jax.Array]]
    act: Callable[[object, jax.Array], jax.Array]  # noise-free policy for evaluation
    update: Callable[..., tuple[AgentState, dict]]  # (state, batch, is_demo=None)


def make_agent(
    cfg: AgentConfig,
    obs_dim: int,
    act_dim: int,
    controllers: Sequence[Callable[[jax.Array], jax.Array]],
    algo: str = "ddpgwb",
    goal_offset=None,
    image_shape: tuple[int, ...] | None = None,
    obs_scale: tuple | None = None,
    obs_features: Callable[[jax.Array], jax.Array] | None = None,
) -> Agent:
    """Builds the DDPGwB agent.

    Args:
      cfg: learner settings (the switches mixed_q, base_bootstrap, bc_filter, target_actor
        select the ablations).
      obs_dim: observation size.
      act_dim: action size.
      controllers: K >= 1 pure base controllers `obs [obs_dim] -> action [act_dim]` (ddpgfd
        uses none at learning time; residual adds the first to its policy).
      algo: ddpgwb, ddpgfd, residual or her.
      goal_offset: her only: the task's goal offset from object 1 (see `ddpgwb_jax.her`); the
        networks then see the observation with the goal appended, and `act`/`explore` append
        the desired goal themselves.
      image_shape: image policies only: (views, height, width, 3) of the uint8 frames the actor
        sees (with the proprioception at the head of obs); the critic and the base controllers
        keep the state. `act`, `explore` then take the frames and batches carry `frames` and
        `next_frames`.
      obs_scale: (centre, spread) of the observation entries [obs_dim] each; with
        `cfg.obs_norm` the state networks see (obs - centre) / spread (HER's goal is scaled
        like the position of object 0). None: unscaled.
      obs_features: with `cfg.rel_features`, a pure function [..., obs_dim] -> [..., F] whose
        output the state networks see after the (scaled) observation (the env's
        hand-to-object and object-to-target offsets). None: no features.
        The state networks are the critic and, unless `image_shape` is given, the actor.

    Returns:
      Agent(init, explore, act, update).
    """
    if not controllers:
        raise ValueError("DDPGwB needs at least one base controller")
    if algo not in ("ddpgwb", "ddpgfd", "residual", "her"):
        raise ValueError(f"unknown algo {algo!r}; valid algos: ddpgwb, ddpgfd, residual, her")
    if algo == "her":
        from ddpgwb_jax import her

        def policy_input(obs):
            return her.with_goal(obs, her.desired_goal(obs, goal_offset))

        net_obs_dim = obs_dim + 3
    else:
        policy_input, net_obs_dim = (lambda obs: obs), obs_dim
    if image_shape is not None and algo != "ddpgwb":
        raise ValueError(f"image observations are supported for ddpgwb, not {algo}")
    uses_base = algo == "ddpgwb"  # base actions in exploration, target and BC
    # What the state networks see: the observation (scaled), then the env's offset features.
    # An env without an obs_scale / obs_features leaves that part out.
    if cfg.obs_norm and obs_scale is not None:
        centre, spread = (jnp.asarray(x, jnp.float32) for x in obs_scale)
        if algo == "her":  # the goal is scaled like object 0's position
            centre, spread = (jnp.concatenate([x, x[her.ACHIEVED]]) for x in (centre, spread))

        def norm(net_obs):
            return (net_obs - centre) / spread
    else:
        def norm(net_obs):
            return net_obs
    if cfg.rel_features and obs_features is not None:
        def net_input(net_obs):
            return jnp.concatenate([norm(net_obs), obs_features(net_obs[..., :obs_dim])], -1)
    else:
        net_input = norm
    if image_shape is None:
        # Residual RL starts from the base controller: a zero residual (Silver et al. 2018)
        actor = Actor(act_dim=act_dim, hidden=(cfg.hidden, cfg.hidden),
                      zero_output=algo == "residual", dtype=cfg.net_dtype)
    else:
        actor = ImageActor(act_dim=act_dim, hidden=(cfg.hidden, cfg.hidden),
                           dtype=cfg.image_dtype)

    def pi(actor_params, net_obs: jax.Array, frames: jax.Array | None) -> jax.Array:
        """mu from the network's input: the state (with HER's goal), or frames + proprio."""
        if image_shape is None:
            return actor.apply(actor_params, net_input(net_obs))
        return actor.apply(actor_params, frames, net_obs)
    critic = Critic(hidden=(cfg.hidden, cfg.hidden), dtype=cfg.net_dtype)

    def q_value(critic_params, net_obs: jax.Array, action: jax.Array) -> jax.Array:
        return critic.apply(critic_params, net_input(net_obs), action)

    def adam(lr: float) -> optax.GradientTransformation:
        return optax.flatten(optax.adam(lr)) if cfg.flat_opt else optax.adam(lr)

    actor_opt, critic_opt = adam(cfg.actor_lr), adam(cfg.critic_lr)

    def base_actions(obs: jax.Array) -> jax.Array:
        """[..., obs_dim] -> [..., K, act_dim]."""
        flat = obs.reshape(-1, obs_dim)
        acts = jnp.stack([jax.vmap(c)(flat) for c in controllers], axis=1)
        return acts.reshape(*obs.shape[:-1], len(controllers), act_dim)

    def init(key: jax.Array) -> AgentState:
        key_actor, key_critic = jax.random.split(key)
        obs, act = jnp.zeros((net_obs_dim,)), jnp.zeros((act_dim,))
        if image_shape is None:
            actor_params = actor.init(key_actor, net_input(obs))
        else:
            actor_params = actor.init(key_actor, jnp.zeros(image_shape, jnp.uint8), obs)
        critic_params = critic.init(key_critic, net_input(obs), act)
        return AgentState(actor_params, critic_params, actor_params, critic_params,
                          actor_opt.init(actor_params), critic_opt.init(critic_params),
                          jnp.int32(0))

    def act(actor_params, obs: jax.Array, frames: jax.Array | None = None) -> jax.Array:
        """Noise-free policy (evaluation): mu(s), or clip(b(s) + scale mu(s)) for residual."""
        mu = pi(actor_params, policy_input(obs), frames)
        if algo == "residual":
            return jnp.clip(controllers[0](obs) + cfg.residual_scale * mu, -1.0, 1.0)
        return mu

    def explore(state: AgentState, obs: jax.Array, epsilon: jax.Array, key: jax.Array,
                frames: jax.Array | None = None):
        """One observation [obs_dim] -> (env action, stored action), both [act_dim]."""
        key_mix, key_member, key_noise = jax.random.split(key, 3)
        noise = cfg.noise_std * jax.random.normal(key_noise, (act_dim,))
        if algo == "residual":  # the noise keeps its size in the executed action
            scale = cfg.residual_scale
            residual = jnp.clip(pi(state.actor_params, obs, None) + noise / scale, -1.0, 1.0)
            return jnp.clip(controllers[0](obs) + scale * residual, -1.0, 1.0), residual
        if algo in ("ddpgfd", "her"):  # plain DDPG exploration
            action = jnp.clip(pi(state.actor_params, policy_input(obs), frames) + noise, -1, 1)
            return action, action
        # ddpgwb: Mixed Q-control
        base = base_actions(obs)  # [K, A]
        mu = pi(state.actor_params, obs, frames)
        greedy = mu
        if cfg.mixed_q:
            candidates = jnp.concatenate([mu[None], base])  # [K + 1, A]
            q = q_value(state.critic_params, jnp.broadcast_to(obs, (len(candidates), obs_dim)),
                             candidates)
            greedy = candidates[jnp.argmax(q)]
        member = jax.random.randint(key_member, (), 0, len(controllers))
        action = jnp.where(jax.random.uniform(key_mix) < epsilon, base[member], greedy)
        action = jnp.clip(action + noise, -1.0, 1.0)
        return action, action

    def critic_loss_fn(critic_params, state: AgentState, batch: Transition, base_t: jax.Array):
        q_tm1 = q_value(critic_params, batch.obs, batch.action)
        next_actor = state.target_actor_params if cfg.target_actor else state.actor_params
        a_t = pi(next_actor, batch.next_obs, batch.next_frames)
        if uses_base:  # one target-critic pass over mu'(s') and the K base actions
            candidates = jnp.concatenate([a_t[:, None], base_t], axis=1)  # [B, K + 1, A]
            next_obs_k = jnp.broadcast_to(batch.next_obs[:, None],
                                          (*candidates.shape[:2], net_obs_dim))
            q_t = q_value(state.target_critic_params, next_obs_k, candidates)
            q_t_actor, q_t_base = q_t[:, 0], q_t[:, 1:]
        else:  # plain DDPG target: no critic pass over base actions
            q_t_actor = q_value(state.target_critic_params, batch.next_obs, a_t)
            q_t_base = jnp.zeros(base_t.shape[:2])
        target = jax.vmap(losses.bootstrap_target, in_axes=(0, 0, 0, 0, None, None))(
            batch.reward, batch.terminated, q_t_actor, q_t_base, cfg.gamma,
            cfg.base_bootstrap and uses_base)
        loss = losses.critic_loss(q_tm1, target)
        return loss, {"critic_loss": loss, "q": jnp.mean(q_tm1), "target": jnp.mean(target)}

    def actor_loss_fn(actor_params, critic_params, obs: jax.Array, frames: jax.Array | None,
                      guide: jax.Array, allowed: jax.Array):
        a = pi(actor_params, obs, frames)
        q_a = q_value(critic_params, obs, a)  # [B], differentiated through mu(s)
        # The guide actions are constants: their critic pass is separate, so the backward pass
        # runs over the B rows of mu(s) only, not over all B * (K + 1) candidates.
        guide = jax.lax.stop_gradient(guide)
        q_g = q_value(critic_params, jnp.broadcast_to(obs[:, None], (*guide.shape[:2],
                                                                     net_obs_dim)), guide)
        # Only allowed rows may clone (DDPGfD: demo transitions); others never beat mu(s).
        q_g = jnp.where(allowed[:, None], q_g, -jnp.inf)
        bc_on = cfg.bc_filter and algo != "residual"
        loss, metrics = losses.actor_loss(a, q_a, guide, q_g, cfg.bc_lambda, bc_on)
        return loss, {**metrics, "actor_loss": loss}

    def update(state: AgentState, batch: Transition, is_demo: jax.Array | None = None):
        """One gradient step of critic then actor on a batch [B, ...]; Polyak targets.

        Args:
          state: the agent.
          batch: transitions [B, ...].
          is_demo: [B] bool, rows from the demonstration buffer (ddpgfd only).

        Returns:
          (new state, metrics).
        """
        n = batch.obs.shape[0]
        if uses_base:
            base_tm1, base_t = base_actions(jnp.stack([batch.obs, batch.next_obs]))  # one pass
            allowed = jnp.ones(n, bool)
        else:  # the guide is the stored action; only demos may be cloned
            base_tm1 = base_t = batch.action[:, None]
            allowed = jnp.zeros(n, bool) if is_demo is None else is_demo
        (_, c_metrics), c_grads = jax.value_and_grad(critic_loss_fn, has_aux=True)(
            state.critic_params, state, batch, base_t)
        c_updates, critic_opt_state = critic_opt.update(c_grads, state.critic_opt_state)
        critic_params = optax.apply_updates(state.critic_params, c_updates)
        (_, a_metrics), a_grads = jax.value_and_grad(actor_loss_fn, has_aux=True)(
            state.actor_params, critic_params, batch.obs, batch.frames, base_tm1, allowed)
        a_updates, actor_opt_state = actor_opt.update(a_grads, state.actor_opt_state)
        actor_params = optax.apply_updates(state.actor_params, a_updates)
        new_state = AgentState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_actor_params=optax.incremental_update(actor_params, state.target_actor_params,
                                                         cfg.tau),
            target_critic_params=optax.incremental_update(critic_params,
                                                          state.target_critic_params, cfg.tau),
            actor_opt_state=actor_opt_state,
            critic_opt_state=critic_opt_state,
            steps=state.steps + 1,
        )
        return new_state, {**c_metrics, **a_metrics}

    return Agent(init=init, explore=explore, act=act, update=update)
