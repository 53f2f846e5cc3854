"""Base controllers: the reference law's and the precise template's phases on hand-made
observations, the height mapping, and solving random starts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ddpgwb_jax.controllers import (
    CONTROLLERS,
    make_controller,
    reference_action,
    template_action,
    wrap_quarter_turn,
)
from ddpgwb_jax.envs import EnvConfig, make_env
from ddpgwb_jax.envs.iiwa import ref_height


def _obs(ee, opening, force, obj0, obj1, ee_yaw=0.0, obj0_yaw=0.0):
    o = np.zeros(20, np.float32)
    o[0:3], o[5], o[6], o[7] = ee, ee_yaw, opening, force
    o[8:11], o[13], o[14:17] = obj0, obj0_yaw, obj1
    return jnp.asarray(o)


P = CONTROLLERS["stacking"]["precise"]
act = jax.jit(template_action)
ref = jax.jit(reference_action)
T, O1 = np.tanh, [0.6, -0.1, 0.025]


def test_unknown_names_list_valid_ones():
    with pytest.raises(ValueError, match="valid tasks: stacking, block_cup, cup_cup"):
        make_controller("pour")
    with pytest.raises(ValueError, match="valid controllers: default, base0, base1, precise"):
        make_controller("stacking", "base2")


def test_quarter_turn_wrap():
    np.testing.assert_allclose(wrap_quarter_turn(jnp.array([0.1, np.pi / 2 + 0.1, -0.9])),
                               [0.1, 0.1, -0.9 + np.pi / 2], atol=1e-6)


def test_reference_heights_map_through_the_hand_geometry():
    # the reference's hand is 0.245 m above our grasp point at equal fingertip height
    assert ref_height(0.25) == pytest.approx(0.005) and ref_height(0.65) == pytest.approx(0.405)
    cfg = EnvConfig()
    assert cfg.workspace_low[2] == pytest.approx(0.02)  # raised: the fingertips on the table
    assert cfg.workspace_high[2] == pytest.approx(0.405)
    assert cfg.start_pos[2] == pytest.approx(0.355)
    # z1 (hand above object 0) is mapped, z3 (object centre) is not
    assert CONTROLLERS["stacking"]["default"].reach_dz == pytest.approx(0.24 - 0.245)
    assert CONTROLLERS["cup_cup"]["default"].reach_dz == pytest.approx(0.28 - 0.245)
    assert CONTROLLERS["block_cup"]["default"].carry_z == pytest.approx(0.25)
    assert CONTROLLERS["cup_cup"]["base0"].reach_dz == pytest.approx(0.30 - 0.245)
    assert CONTROLLERS["cup_cup"]["base0"].reopen_below == pytest.approx(0.45 - 0.245)


def test_reference_reach_descends_at_once_and_closes_below_the_grasp_height():
    p = CONTROLLERS["stacking"]["default"]
    o0 = [0.5, 0.1, 0.025]
    far = ref(_obs([0.55, 0.0, 0.37], 0.4, 0.0, o0, O1), p)
    # xy and z together, no hover: z toward o_z - 0.005, gripper untouched
    np.testing.assert_allclose(far[:3], T(5 * np.array([-0.05, 0.1, 0.02 - 0.37])), rtol=1e-5)
    assert far[4] == 0.0
    turned = ref(_obs([0.55, 0.0, 0.37], 0.4, 0.0, o0, O1, obj0_yaw=0.3), p)
    assert turned[3] == pytest.approx(np.tanh(2 * 0.3), rel=1e-5)  # Kp 2 for yaw
    low = ref(_obs([0.51, 0.1, 0.021], 0.4, 0.0, o0, O1), p)  # within close_tol of 0.02
    assert low[4] == pytest.approx(np.tanh(2 * (0.0 - 0.4)), rel=1e-5)  # close
    assert low[0] == pytest.approx(np.tanh(5 * -0.01), rel=1e-5)  # still centring


def test_reference_carry_gate_lowers_then_opens():
    p = CONTROLLERS["block_cup"]["default"]
    cup = [0.6, -0.1, 0.075]
    held = ref(_obs([0.5, 0.1, 0.06], 0.17, 7.0, [0.5, 0.1, 0.05], cup), p)
    np.testing.assert_allclose(held[:3], T(5 * np.array([0.1, -0.2, 0.25 - 0.05])), rtol=1e-5)
    assert held[4] == pytest.approx(np.tanh(2 * -0.17), rel=1e-5)  # kept closing
    over = ref(_obs([0.61, -0.1, 0.26], 0.17, 7.0, [0.61, -0.1, 0.25], cup), p)
    assert over[2] == pytest.approx(np.tanh(5 * (0.15 - 0.25)), rel=1e-5)  # lower
    assert over[4] < 0  # not yet below 0.2: still closed
    low = ref(_obs([0.61, -0.1, 0.2], 0.17, 7.0, [0.61, -0.1, 0.19], cup), p)
    assert low[4] == pytest.approx(np.tanh(2 * (0.2 - 0.17)), rel=1e-5)  # open


def test_ensemble_pair_differs_where_spec_says():
    b0, b1 = CONTROLLERS["cup_cup"]["base0"], CONTROLLERS["cup_cup"]["base1"]
    g, blue = [0.5, 0.1, 0.075], [0.6, -0.1, 0.075]
    # reaching far off in xy: base0 descends at once, base1 first aligns
    a0 = ref(_obs([0.6, 0.0, 0.3], 0.4, 0.0, g, blue), b0)
    a1 = ref(_obs([0.6, 0.0, 0.3], 0.4, 0.0, g, blue), b1)
    assert a0[2] < 0 and a1[2] == 0.0
    # both aim without the reference's fixed offset: 2 cm short in x, 1 cm over in y
    np.testing.assert_allclose(a0[:2], T(5 * np.array([0.5 - 0.02 - 0.6, 0.1 + 0.01])), rtol=1e-5)
    # above the grasp height and below the reopen height: open
    mid = ref(_obs([0.48, 0.11, 0.2], 0.0, 0.0, g, blue), b0)
    assert mid[4] == pytest.approx(np.tanh(2 * 0.2), rel=1e-5)
    # held, over the target: base0 opens at once at carry height, base1 lowers first
    over = _obs([0.6, -0.1, 0.40], 0.17, 7.0, [0.6, -0.1, 0.35], blue)
    d0, d1 = ref(over, b0), ref(over, b1)
    assert d0[4] > 0 and d0[2] == pytest.approx(0.0, abs=1e-6)
    assert d1[4] < 0 and d1[2] < 0
    # held, low and far: base1 lifts straight up, base0 moves across
    lowfar = _obs([0.5, 0.1, 0.15], 0.17, 7.0, [0.5, 0.1, 0.1], blue)
    l0, l1 = ref(lowfar, b0), ref(lowfar, b1)
    assert l1[0] == 0.0 and l1[1] == 0.0 and l1[2] > 0 and l0[0] > 0


def test_precise_reach_phase_hovers_then_descends_then_closes():
    far = act(_obs([0.55, 0.0, 0.37], 0.4, 0.0, [0.5, 0.1, 0.025], [0.6, -0.1, 0.025]), P)
    np.testing.assert_allclose(far[:2], np.tanh(5 * np.array([-0.05, 0.1])), rtol=1e-5)
    assert far[2] < 0 and far[4] == 1.0  # towards the hover height, gripper open
    aligned = act(_obs([0.5, 0.1, 0.2], 0.4, 0.0, [0.5, 0.1, 0.025], [0.6, -0.1, 0.025]), P)
    assert aligned[2] == pytest.approx(np.tanh(5 * (0.025 - 0.2)), rel=1e-5)  # down to grasp
    at_grasp = act(_obs([0.5, 0.1, 0.03], 0.4, 0.0, [0.5, 0.1, 0.025], [0.6, -0.1, 0.025]), P)
    assert at_grasp[4] == -1.0  # close


def test_precise_carry_phase_moves_object_over_target_and_releases():
    held = act(_obs([0.5, 0.1, 0.05], 0.22, 7.0, [0.5, 0.1, 0.05], [0.6, -0.1, 0.025]), P)
    np.testing.assert_allclose(held[:3], np.tanh(5 * np.array([0.1, -0.2, 0.05])), rtol=1e-5)
    assert held[4] == -1.0 and held[3] == 0.0  # keep holding; already square to the target
    over = act(_obs([0.6, -0.1, 0.085], 0.22, 7.0, [0.6, -0.1, 0.085], [0.6, -0.1, 0.025]), P)
    assert over[4] == 1.0  # within tolerance and at release height: open


def test_actions_stay_in_range():
    obs = jax.random.uniform(jax.random.key(0), (256, 20), minval=-1, maxval=1)
    for task in CONTROLLERS:
        for v in CONTROLLERS[task]:
            a = jax.vmap(make_controller(task, v))(obs)
            assert a.shape == (256, 5) and bool(jnp.all(jnp.abs(a) <= 1.0))


# Each default controller (the reference law) on 16 seeded random starts: object 0 picked up in
# most, and at least this many solved (measured on a 2-core AMD EPYC, XLA:CPU, over 32 starts:
# 81%, 28% and 19%; a count over many starts, since a marginal episode can flip with the host
# CPU under fast math). Cup-cup's default solves too few for a count over 16 starts to be a
# stable floor; there the test asks only that it picks the green cup up.
MIN_SUCCESSES = {"stacking": 8, "block_cup": 2}
MIN_LIFTED = 12


@pytest.mark.slow
@pytest.mark.parametrize("task", ["stacking", "block_cup", "cup_cup"])
def test_default_controller_solves_random_starts(task):
    env = make_env(task)
    policy = make_controller(task)
    rest = env.spec.object_z[0]

    def run(keys):
        def body(s, _):
            s = jax.vmap(env.step)(s, jax.vmap(policy)(s.obs))
            return s, (s.success, s.obs[:, 10] > rest + 0.02)

        return jax.lax.scan(body, jax.vmap(env.reset)(keys), None, length=100)[1]

    success, lifted = jax.jit(run)(jax.random.split(jax.random.key(0), 16))
    success, lifted = np.asarray(success).any(axis=0), np.asarray(lifted).any(axis=0)
    assert lifted.sum() >= MIN_LIFTED, f"{task}: object 0 picked up in {lifted.sum()} of 16"
    if task in MIN_SUCCESSES:
        assert success.sum() >= MIN_SUCCESSES[task], f"{task}: {success.sum()} of 16 solved"
