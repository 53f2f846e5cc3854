"""A new algorithm or task takes one module and one registry call, nothing else."""

import dataclasses

import jax
import numpy as np
import pytest

from ddpgwb_jax import tasks
from ddpgwb_jax.agent import registry
from ddpgwb_jax.config import resolve, validate
from ddpgwb_jax.training import make_train, seed_keys
from tests.test_train import CFG, CONTROLLERS
from tests.toy_env import ToyEnv


@pytest.fixture
def fresh_registries(monkeypatch):
    """Registrations made in a test are undone after it."""
    monkeypatch.setattr(registry, "ALGORITHMS", dict(registry.ALGORITHMS))
    monkeypatch.setattr(tasks, "TASKS", dict(tasks.TASKS))


def test_a_registered_algorithm_is_named_checked_and_trained(fresh_registries):
    with pytest.raises(ValueError, match="unknown algo 'plain_ddpg'; valid algos: ddpgwb, "):
        resolve(["algo=plain_ddpg"])
    registry.register("plain_ddpg", "tests.plain_ddpg", "DDPG without base controllers")
    assert resolve(["algo=plain_ddpg"]).algo == "plain_ddpg"
    cfg = validate(dataclasses.replace(CFG, algo="plain_ddpg", total_steps=800))
    out = jax.jit(jax.vmap(make_train(cfg, ToyEnv(), CONTROLLERS).train))(seed_keys(cfg))
    assert np.all(np.isfinite(np.asarray(out.curves.critic_loss)))
    assert int(out.curves.updates[0, -1]) > 0
    # no base controller anywhere: exploration ignores epsilon, the actor loss has no BC term
    assert np.all(np.asarray(out.curves.bc_mask) == 0)
    with pytest.raises(ValueError, match="obs=image runs with algo=ddpgwb only"):
        resolve(["algo=plain_ddpg", "obs=image"])


@pytest.mark.slow  # builds an MJX env
def test_a_registered_task_has_an_env_controllers_and_a_her_goal(fresh_registries):
    from ddpgwb_jax.agent import her
    from ddpgwb_jax.controllers import controller_params, make_controller
    from ddpgwb_jax.envs import make_env

    with pytest.raises(ValueError, match="unknown task 'lift'; valid tasks: stacking, "):
        resolve(["task=lift"])
    tasks.register("lift", "tests.lift_task")
    assert resolve(["task=lift"]).task == "lift"
    env = make_env("lift")
    state = jax.jit(env.reset)(jax.random.key(0))
    assert state.obs.shape == (env.obs_dim,) and not bool(state.success)
    assert controller_params("lift", "precise").carry_z == 0.20
    action = jax.jit(make_controller("lift"))(state.obs)
    assert action.shape == (env.act_dim,) and np.all(np.abs(np.asarray(action)) <= 1)
    assert her.goal_offset("lift") == (0.0, 0.0, 0.10)
