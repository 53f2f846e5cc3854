"""Base controllers: the template's phases on hand-made observations, and solving fixed starts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ddpgwb_jax.controllers import CONTROLLERS, make_controller, template_action, wrap_quarter_turn
from ddpgwb_jax.envs import make_env


def _obs(ee, opening, force, obj0, obj1, ee_yaw=0.0, obj0_yaw=0.0):
    o = np.zeros(20, np.float32)
    o[0:3], o[5], o[6], o[7] = ee, ee_yaw, opening, force
    o[8:11], o[13], o[14:17] = obj0, obj0_yaw, obj1
    return jnp.asarray(o)


P = CONTROLLERS["stacking"]["default"]
act = jax.jit(template_action)


def test_unknown_names_list_valid_ones():
    with pytest.raises(ValueError, match="valid tasks: stacking, block_cup, cup_cup"):
        make_controller("pour")
    with pytest.raises(ValueError, match="valid controllers: default, base0, base1"):
        make_controller("stacking", "base2")


def test_quarter_turn_wrap():
    np.testing.assert_allclose(wrap_quarter_turn(jnp.array([0.1, np.pi / 2 + 0.1, -0.9])),
                               [0.1, 0.1, -0.9 + np.pi / 2], atol=1e-6)


def test_reach_phase_hovers_then_descends_then_closes():
    far = act(_obs([0.55, 0.0, 0.37], 0.4, 0.0, [0.5, 0.1, 0.025], [0.6, -0.1, 0.025]), P)
    np.testing.assert_allclose(far[:2], np.tanh(5 * np.array([-0.05, 0.1])), rtol=1e-5)
    assert far[2] < 0 and far[4] == 1.0  # towards the hover height, gripper open
    aligned = act(_obs([0.5, 0.1, 0.2], 0.4, 0.0, [0.5, 0.1, 0.025], [0.6, -0.1, 0.025]), P)
    assert aligned[2] == pytest.approx(np.tanh(5 * (0.025 - 0.2)), rel=1e-5)  # down to grasp
    at_grasp = act(_obs([0.5, 0.1, 0.03], 0.4, 0.0, [0.5, 0.1, 0.025], [0.6, -0.1, 0.025]), P)
    assert at_grasp[4] == -1.0  # close
    turned = act(_obs([0.55, 0.0, 0.37], 0.4, 0.0, [0.5, 0.1, 0.025], [0.6, -0.1, 0.025],
                      obj0_yaw=0.3), P)
    assert turned[3] == pytest.approx(np.tanh(2 * 0.3), rel=1e-5)  # Kp 2 for yaw


def test_carry_phase_moves_object_over_target_and_releases():
    held = act(_obs([0.5, 0.1, 0.05], 0.22, 7.0, [0.5, 0.1, 0.05], [0.6, -0.1, 0.025]), P)
    np.testing.assert_allclose(held[:3], np.tanh(5 * np.array([0.1, -0.2, 0.05])), rtol=1e-5)
    assert held[4] == -1.0 and held[3] == 0.0  # keep holding; already square to the target
    over = act(_obs([0.6, -0.1, 0.085], 0.22, 7.0, [0.6, -0.1, 0.085], [0.6, -0.1, 0.025]), P)
    assert over[4] == 1.0  # within tolerance and at release height: open
    lifting = CONTROLLERS["stacking"]["base1"]
    low = act(_obs([0.5, 0.1, 0.03], 0.22, 7.0, [0.5, 0.1, 0.03], [0.6, -0.1, 0.025]), lifting)
    assert low[0] == 0.0 and low[1] == 0.0 and low[2] > 0  # base1 lifts clear first


def test_actions_stay_in_range():
    obs = jax.random.uniform(jax.random.key(0), (256, 20), minval=-1, maxval=1)
    for task in CONTROLLERS:
        for v in CONTROLLERS[task]:
            a = jax.vmap(make_controller(task, v))(obs)
            assert a.shape == (256, 5) and bool(jnp.all(jnp.abs(a) <= 1.0))


# Successes each default controller must reach on 16 seeded random starts (measured on a 2-core
# AMD EPYC, XLA:CPU: 16, 15 and 6 of 16; their 1000-episode rates are about 94%, 89% and 48%).
# A count over many starts, not one chosen start: a marginal episode can flip with the host CPU
# under fast math (one chosen cup-cup start, solved on other hosts, failed on an AVX2-only one
# with the same packages).
MIN_SUCCESSES = {"stacking": 12, "block_cup": 12, "cup_cup": 3}


@pytest.mark.parametrize("task", list(MIN_SUCCESSES))
def test_default_controller_solves_random_starts(task):
    env = make_env(task)
    policy = make_controller(task)

    def run(keys):
        def body(s, _):
            s = jax.vmap(env.step)(s, jax.vmap(policy)(s.obs))
            return s, s.success

        return jax.lax.scan(body, jax.vmap(env.reset)(keys), None, length=100)[1]

    success = np.asarray(jax.jit(run)(jax.random.split(jax.random.key(0), 16))).any(axis=0)
    assert success.sum() >= MIN_SUCCESSES[task], f"{task}: {success.sum()} of 16 starts solved"
