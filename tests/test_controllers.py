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


# Fixed easy starts: objects far apart (the carried object has risen clear of the cup rim by the
# time it gets there) and square to the hand.
STARTS = {
    "stacking": ([[0.5, 0.08], [0.6, -0.08]], [0.0, 0.2]),
    "block_cup": ([[0.45, 0.12], [0.65, -0.1]], [0.0, 0.0]),
    "cup_cup": ([[0.517, 0.005], [0.565, 0.125]], [0.773, -0.657]),
}


@pytest.mark.parametrize("task", list(STARTS))
def test_default_controller_solves_a_fixed_start(task):
    env = make_env(task)
    policy = make_controller(task)
    xy, yaw = map(jnp.asarray, STARTS[task])

    def run():
        def body(s, _):
            s = env.step(s, policy(s.obs))
            return s, s.success

        return jax.lax.scan(body, env.reset_to(xy, yaw), None, length=100)[1]

    success = np.asarray(jax.jit(run)())
    assert success.any(), f"{task}: no success within 100 steps"
