"""evaluate(): exact metrics on the toy env, step limits, and the CLI's argument errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ddpgwb_jax.evaluate import parse_args
from ddpgwb_jax.evaluation import evaluate, summarize
from tests.toy_env import ToyEnv


def _starts(key, n):
    keys = jax.random.split(key, n)
    return np.array([float(ToyEnv().reset(k).obs[0]) for k in keys])


def test_exact_metrics_on_toy_env(key):
    env = ToyEnv()
    policy = lambda obs: jnp.where(obs > 0, 1.0, -1.0)  # noqa: E731  go the way you lean
    m = jax.jit(lambda k: evaluate(policy, env, k, 64))(key)
    x0 = _starts(key, 64)
    steps = np.ceil((1.0 - np.abs(x0)) / 0.25 - 1e-6).astype(int)  # until |x| reaches 1
    np.testing.assert_array_equal(np.asarray(m.success), x0 > 0)
    np.testing.assert_array_equal(np.asarray(m.steps), steps)
    np.testing.assert_array_equal(np.asarray(m.misbehaviour), x0 <= 0)  # passed x < -0.9
    np.testing.assert_array_equal(np.asarray(m.ret), (x0 > 0).astype(float))
    s = summarize(m)
    assert s["success_rate"] == pytest.approx(np.mean(x0 > 0))
    assert s["mean_steps"] == pytest.approx(steps[x0 > 0].mean())
    assert s["misbehaviour_rate"] == pytest.approx(np.mean(x0 <= 0))


def test_truncation_and_traced_step_limit(key):
    env = ToyEnv()
    still = lambda obs: jnp.zeros(1)  # noqa: E731  never finishes
    fn = jax.jit(lambda k, limit: evaluate(still, env, k, 8, step_limit=limit))
    assert np.all(np.asarray(fn(key, 10).steps) == 10)  # the env's own truncation
    assert np.all(np.asarray(fn(key, 3).steps) == 3)  # a shorter traced limit, same compile
    assert fn._cache_size() == 1
    assert summarize(fn(key, 3))["success_rate"] == 0.0
    assert summarize(fn(key, 3))["mean_steps"] == 0.0  # no successes: defined as 0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["task=pouring"], "valid tasks: stacking, block_cup, cup_cup, all"),
        (["policy=base2"], "valid policies: default, base0, base1, all"),
        (["episodes=lots"], "bad value 'lots' for episodes"),
        (["epsiodes=3"], "unknown key 'epsiodes'; valid keys: task, policy, episodes"),
        (["out=/no/such/dir/x.json"], "output folder does not exist"),
    ],
)
def test_cli_errors(argv, message):
    with pytest.raises(ValueError, match=message):
        parse_args(argv)
