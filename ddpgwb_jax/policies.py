"""Trained policies from run directories (host side).

A finished run writes `policy.msgpack` next to its `config.json`: the best actor parameters of
every seed. `load_policy` rebuilds the run's actor from its config and closes over one seed's
parameters, giving the same `obs -> action` (or `(obs, frames) -> action` for image policies)
functions that evaluation uses for base controllers. `load_training_state` reads a run's whole
checkpoint (critic and replay buffer too), for the probes that look inside a run.
"""

import json
from pathlib import Path
from typing import Callable, NamedTuple

import jax

from ddpgwb_jax import checkpoint
from ddpgwb_jax.config import TrainConfig, from_dict
from ddpgwb_jax.names import POLICY_FILE


class TrainedPolicy(NamedTuple):
    """A finished run's actor, ready to act."""

    cfg: TrainConfig  # the run's config
    act: Callable  # obs -> action, or (obs, frames) -> action
    image: bool  # the policy takes frames too
    params: object  # this seed's actor parameters
    apply: Callable  # (params, obs[, frames]) -> action: `act` with the parameters an argument


def run_config(run_dir: str | Path, seed_index: int = 0) -> TrainConfig:
    """The config of a finished run, checked to hold a policy and seed `seed_index` (0-based).

    Raises:
      FileNotFoundError: no config.json or policy.msgpack in run_dir.
      ValueError: seed_index outside the run's seeds.
    """
    run_dir = Path(run_dir)
    for name in ("config.json", POLICY_FILE):
        if not (run_dir / name).is_file():
            raise FileNotFoundError(f"{run_dir} holds no {name}: not a finished training run")
    cfg = from_dict(json.loads((run_dir / "config.json").read_text()))
    if not 0 <= seed_index < cfg.seeds:
        raise ValueError(f"policy_seed={seed_index} is outside the run's {cfg.seeds} seed(s): "
                         f"valid 0..{cfg.seeds - 1}")
    return cfg


def load_policy(run_dir: str | Path, seed_index: int = 0) -> TrainedPolicy:
    """Loads seed `seed_index` (0-based, within the run's sweep) of a finished run's best actor.

    Raises:
      FileNotFoundError: no config.json or policy.msgpack in run_dir.
      ValueError: seed_index outside the run's seeds, or parameters of another config.
    """
    from ddpgwb_jax.training import agent_for, make_env_and_controllers, seed_keys

    run_dir = Path(run_dir)
    cfg = run_config(run_dir, seed_index)
    env, controllers = make_env_and_controllers(cfg)
    image = cfg.obs == "image"
    agent = agent_for(cfg, env, controllers, (2, cfg.image_size, cfg.image_size, 3)
                      if image else None)
    template = jax.eval_shape(lambda k: jax.vmap(agent.init)(k).actor_params, seed_keys(cfg))
    params, _ = checkpoint.restore(run_dir / POLICY_FILE, template)
    params = jax.tree.map(lambda x: x[seed_index], params)
    return TrainedPolicy(cfg=cfg, act=lambda *obs: agent.act(params, *obs), image=image,
                         params=params, apply=agent.act)


class TrainingState(NamedTuple):
    """A run's whole training state, read back from its checkpoint (for probes)."""

    cfg: TrainConfig
    env: object
    controllers: tuple
    trainer: object  # `training.Trainer` of the run
    state: object  # the TrainState pytree, leading axis [seeds]
    meta: dict  # the checkpoint's meta (evaluations done, timings, command)


def load_training_state(run_dir: str | Path, env=None, controllers=None) -> TrainingState:
    """A state-policy run's checkpoint (`checkpoint.msgpack`: agent, replay buffer, best actor).

    `env` and `controllers` replace the task's, as in `runner.run` (tests use a toy env); by
    default they are built from the run's config as the trainer builds them. (An image run's
    checkpoint holds no frames: the runner re-renders them on resume.)

    Raises:
      FileNotFoundError: no checkpoint in run_dir.
      ValueError: a checkpoint of another config.
    """
    from ddpgwb_jax.runner import CHECKPOINT
    from ddpgwb_jax.training import make_env_and_controllers, make_train, seed_keys

    run_dir = Path(run_dir)
    cfg = from_dict(json.loads((run_dir / "config.json").read_text()))
    if env is None:
        env, default_controllers = make_env_and_controllers(cfg)
        controllers = default_controllers if controllers is None else controllers
    trainer = make_train(cfg, env, controllers)
    template = jax.eval_shape(jax.vmap(trainer.init), seed_keys(cfg))
    state, meta = checkpoint.restore(run_dir / CHECKPOINT, template)
    return TrainingState(cfg, env, tuple(controllers), trainer, state, meta)
