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


def test_chunked_episodes_have_the_outcomes_of_one_batch(key):
    env = ToyEnv()

    def noisy(obs, k):  # stochastic: every episode and step needs its own key
        return jnp.where(obs > 0, 1.0, -1.0) * jnp.sign(jax.random.uniform(k, (1,)) - 0.3)

    run = jax.jit(lambda k, b: evaluate(noisy, env, k, 24, policy_key=jax.random.key(7),
                                        max_batch=b), static_argnums=1)
    whole, chunked = run(key, 24), run(key, 5)  # 5 -> four chunks of 6
    for a, b in zip(whole, chunked, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert 0 < int(jnp.sum(whole.success)) < 24  # the noise changes outcomes


@pytest.mark.parametrize(
    "argv, message",
    [
        (["task=pouring"], "valid tasks: stacking, block_cup, cup_cup, all"),
        (["policy=base2"], "valid policies: default, base0, base1, precise, all"),
        (["episodes=lots"], "bad value 'lots' for episodes"),
        (["epsiodes=3"], "unknown key 'epsiodes'; valid keys: task, policy, episodes"),
        (["out=/no/such/dir/x.json"], "output folder does not exist"),
        (["pad_gap=0.1"], r"pad_gap must be in \[0, 0.04\] m, got 0.1"),
        (["ls_iterations=-3"], r"ls_iterations must be a whole number >= 0 \(0: the scene's\)"),
    ],
)
def test_cli_errors(argv, message):
    with pytest.raises(ValueError, match=message):
        parse_args(argv)


def test_a_runs_pad_gap_is_the_evaluations(tmp_path):
    import json

    (tmp_path / "config.json").write_text(json.dumps({"task": "block_cup", "pad_gap": 0.02}))
    (tmp_path / "policy.msgpack").write_bytes(b"")
    cfg = parse_args([f"policy={tmp_path}"])
    assert (cfg.task, cfg.pad_gap) == ("block_cup", 0.02)
    with pytest.raises(ValueError, match="trained with pad_gap=0.02, not 0.0"):
        parse_args([f"policy={tmp_path}", "pad_gap=0"])
    assert parse_args(["pad_gap=0.03"]).pad_gap == 0.03  # base controllers: as given


def test_a_runs_line_search_is_the_evaluations(tmp_path):
    import json

    (tmp_path / "config.json").write_text(json.dumps({"task": "cup_cup", "ls_iterations": 6}))
    (tmp_path / "policy.msgpack").write_bytes(b"")
    cfg = parse_args([f"policy={tmp_path}"])
    assert (cfg.task, cfg.pad_gap, cfg.ls_iterations) == ("cup_cup", 0.0, 6)
    with pytest.raises(ValueError, match="trained with ls_iterations=6, not 30"):
        parse_args([f"policy={tmp_path}", "ls_iterations=30"])
    assert parse_args(["ls_iterations=10"]).ls_iterations == 10  # base controllers: as given


@pytest.mark.slow
def test_trained_policy_round_trip(tmp_path, key):
    import json

    from ddpgwb_jax import checkpoint, config
    from ddpgwb_jax import evaluate as cli
    from ddpgwb_jax.policies import load_policy
    from ddpgwb_jax.training import agent_for, make_env_and_controllers, seed_keys

    cfg = config.resolve(["agent.hidden=8", "seeds=2"])
    env, controllers = make_env_and_controllers(cfg)
    agent = agent_for(cfg, env, controllers)
    params = jax.vmap(agent.init)(seed_keys(cfg)).actor_params
    run = tmp_path / "myrun"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(config.to_dict(cfg)))
    with pytest.raises(ValueError, match="has not finished"):
        cli.parse_args([f"policy={run}"])
    checkpoint.save(run / "policy.msgpack", params, {"seeds": 2})
    obs = env.reset(key).obs
    loaded = load_policy(run, 1)
    second = jax.tree.map(lambda x: x[1], params)
    np.testing.assert_allclose(loaded.act(obs), agent.act(second, obs))
    assert not loaded.image
    with pytest.raises(ValueError, match=r"policy_seed=2 is outside the run's 2 seed\(s\)"):
        load_policy(run, 2)
    with pytest.raises(ValueError, match="trained on stacking, not cup_cup"):
        cli.parse_args([f"policy={run}", "task=cup_cup"])
    out = tmp_path / "r.json"
    assert cli.main([f"policy={run}", "episodes=2", f"out={out}"]) == 0
    result = json.loads(out.read_text())["tasks"]["stacking"]["myrun/seed0"]
    assert result["episodes"] == 2 and 0.0 <= result["success_rate"] <= 1.0


@pytest.mark.slow
def test_episode_video(tmp_path, key):
    import imageio.v3 as iio

    from ddpgwb_jax import video
    from ddpgwb_jax.controllers import make_controller
    from ddpgwb_jax.envs import EnvConfig, make_env
    from ddpgwb_jax.render import make_renderer

    env = make_env("stacking", EnvConfig(episode_length=4))
    render = make_renderer(env.mj_model, height=16, width=24).render
    frames, length = jax.jit(lambda k: video.record(make_controller("stacking"), env, k, 2,
                                                    render))(key)
    assert frames.shape == (5, 2, 2, 16, 24, 3) and frames.dtype == jnp.uint8
    np.testing.assert_array_equal(np.asarray(length), [4, 4])
    clip = video.to_clip(np.asarray(frames), np.asarray(length), hold=3)
    assert clip.shape == (2 * (5 + 3), 16, 48, 3)
    # the hand moves: the first and last frame of an episode differ
    assert not np.array_equal(clip[0], clip[4])
    path = tmp_path / "clip.gif"
    video.write(str(path), clip)
    assert iio.imread(path).shape[1:3] == (16, 48)
    with pytest.raises(ValueError, match="must end in .gif or .mp4"):
        video.check_path(str(tmp_path / "clip.avi"))
