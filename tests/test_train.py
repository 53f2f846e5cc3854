"""The training loop on the toy env: it learns, it is deterministic, seeds are independent and
vmapped seeds equal lone runs, and a stopped-and-resumed run equals an uninterrupted one."""

import dataclasses
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ddpgwb_jax.config import AgentConfig, Session, TrainConfig
from ddpgwb_jax.runner import run
from ddpgwb_jax.training import make_train, seed_keys
from tests.toy_env import ToyEnv

# The toy base controller creeps right at 0.3: it succeeds only from starts x0 >= 0.25 (25%).
CONTROLLERS = [lambda obs: jnp.array([0.3])]
CFG = TrainConfig(
    total_steps=2400, num_envs=8, collect_steps=5, eval_every=400, eval_episodes=50,
    test_episodes=200,
    agent=AgentConfig(batch_size=64, hidden=32, epsilon_decay=1e-3),
)


def quiet(**kw) -> Session:
    """A session without a progress bar (tests print nothing)."""
    return Session(progress=False, **kw)


@functools.lru_cache(maxsize=None)
def compiled_train(cfg: TrainConfig = CFG):
    return jax.jit(jax.vmap(make_train(cfg, ToyEnv(), CONTROLLERS).train))


def leaves(tree) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def test_learns_to_beat_the_base_controller():
    out = compiled_train()(seed_keys(dataclasses.replace(CFG, seeds=2)))
    assert out.curves.eval_success.shape == (2, CFG.num_evals)
    assert np.all(np.isfinite(np.asarray(out.curves.critic_loss)))
    first_train = np.asarray(out.curves.train_success)[:, 0]
    assert np.all(np.abs(first_train - 0.25) < 0.15)  # early episodes are the base controller's
    assert np.all(np.asarray(out.test.success) >= 0.95)  # the learned actor goes straight right
    assert np.all(np.asarray(out.curves.epsilon)[:, -1] == 0.0)


def test_same_key_gives_bit_identical_parameters():
    keys = seed_keys(dataclasses.replace(CFG, seeds=2))
    a, b = compiled_train()(keys), compiled_train()(keys)
    for x, y in zip(leaves(a.state.agent), leaves(b.state.agent), strict=True):
        np.testing.assert_array_equal(x, y)
    # and different seeds learn different parameters
    p = a.state.agent.actor_params
    assert not np.array_equal(*[np.asarray(jax.tree.leaves(p)[0])[i] for i in (0, 1)])


def test_a_seed_in_a_vmapped_batch_equals_the_seed_run_alone():
    """Seed 1 of a 3-seed batch against seed 1 alone, after one evaluation period (165 updates).

    Not bit-equal: XLA's batched matmul on CPU sums in another order than the unbatched one
    (about 2e-6 on a 64 x 32 product), and over thousands of updates such differences grow as
    in any chaotic system; the CPU fast-math flags of the test run reassociate more (measured:
    transitions 1e-4 apart, actor weights 4.8e-4 after the period; 1.2e-7 without the flags).
    A seed mixed up with another (shared keys, a reduction across seeds) differs by O(1) at once:
    another seed's actor weights are 3.3 apart.
    """
    trainer = make_train(CFG, ToyEnv(), CONTROLLERS)
    init, period = jax.jit(jax.vmap(trainer.init)), jax.jit(jax.vmap(trainer.run_period))
    batch, rec_b = period(init(seed_keys(dataclasses.replace(CFG, seeds=3))))
    alone, rec_a = period(init(seed_keys(dataclasses.replace(CFG, seed=1, seeds=1))))
    other, _ = period(init(seed_keys(CFG)))  # seed 0: a genuinely different run
    for x, y, _z in zip(leaves(batch.agent), leaves(alone.agent), leaves(other.agent), strict=True):
        np.testing.assert_allclose(x[1], y[0], rtol=0, atol=2e-3)
    assert max(np.max(np.abs(x[1] - z[0])) for x, z in zip(
        leaves(batch.agent.actor_params), leaves(other.agent.actor_params), strict=True)) > 0.5
    # the same transitions
    for x, y in zip(leaves(batch.replay), leaves(alone.replay), strict=True):
        np.testing.assert_allclose(x[1], y[0], rtol=0, atol=1e-3)
    assert int(rec_b.train_episodes[1]) == int(rec_a.train_episodes[0])


@pytest.mark.slow
def test_resumed_run_equals_the_uninterrupted_run(tmp_path):
    cfg = dataclasses.replace(CFG, seeds=2)
    every = quiet(checkpoint_every=1)
    full = run(cfg, tmp_path / "full", env=ToyEnv(), controllers=CONTROLLERS, session=every)
    stopped = run(cfg, tmp_path / "part", env=ToyEnv(), controllers=CONTROLLERS,
                  command="first", session=quiet(checkpoint_every=1, stop_after=2))
    assert stopped is None and not (tmp_path / "part" / "summary.json").exists()
    resumed = run(cfg, tmp_path / "part", resume=True, env=ToyEnv(), controllers=CONTROLLERS,
                  command="second", session=every)
    for a, b in zip(full["seeds"], resumed["seeds"], strict=True):
        assert {k: v for k, v in a.items() if k != "wall_s"} == \
               {k: v for k, v in b.items() if k != "wall_s"}

    def curve(name):
        text = (tmp_path / name / "metrics.jsonl").read_text()
        rows = [json.loads(ln) for ln in text.splitlines()]
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]

    assert curve("full") == curve("part")
    assert len(curve("full")) == cfg.num_evals * cfg.seeds
    # the run keeps the command that started it and lists the session that resumed it
    summary = json.loads((tmp_path / "part" / "summary.json").read_text())
    assert summary["command"] == "first" and summary["resumes"] == ["second"]


def test_a_run_like_the_last_one_takes_its_compiled_programs(tmp_path):
    """A run with the last run's config (its first seed aside), env, controllers and devices
    (a resume, the same run again, the next seeds of a cell) takes its programs and gives
    what programs built for it would; any other run builds its own."""
    from ddpgwb_jax import runner
    from tests.toy_env import ToyConfig

    cfg = dataclasses.replace(CFG, total_steps=800, test_episodes=50)

    def go(name, cfg=cfg, env=None, controllers=CONTROLLERS):
        out = run(cfg, tmp_path / name, env=env or ToyEnv(), controllers=controllers,
                  session=quiet())
        return [{k: v for k, v in s.items() if k != "wall_s"} for s in out["seeds"]]

    first = go("a")
    built = runner._LAST["programs"]
    assert go("b") == first and runner._LAST["programs"] is built
    other_seed = go("c", cfg=dataclasses.replace(cfg, seed=1))
    assert runner._LAST["programs"] is built and other_seed != first
    runner._LAST.clear()  # the same seed with programs built for it
    assert go("d", cfg=dataclasses.replace(cfg, seed=1)) == other_seed
    built = runner._LAST["programs"]
    for other in ({"cfg": dataclasses.replace(cfg, seeds=2)},
                  {"env": ToyEnv(ToyConfig(episode_length=7))},
                  {"controllers": [lambda obs: jnp.array([0.3])]}):
        go("other", **other)
        assert runner._LAST["programs"] is not built
        built = runner._LAST["programs"]


@pytest.mark.slow
def test_a_time_limit_stops_checkpointed_and_each_session_has_its_own(tmp_path):
    from ddpgwb_jax import checkpoint

    cfg = CFG
    rare = quiet(checkpoint_every=100)  # no periodic checkpoints
    late = quiet(checkpoint_every=100, stop_after_s=1e-9)  # past after the first period
    ckpt = tmp_path / "part" / "checkpoint.msgpack"
    assert run(cfg, tmp_path / "part", env=ToyEnv(), controllers=CONTROLLERS,
               session=late) is None
    assert checkpoint.read_meta(ckpt)["evals"] == 1
    assert run(cfg, tmp_path / "part", resume=True, env=ToyEnv(),
               controllers=CONTROLLERS, session=late) is None
    assert checkpoint.read_meta(ckpt)["evals"] == 2  # a resumed session's clock starts anew
    roomy = quiet(checkpoint_every=100, stop_after_s=1e6)
    resumed = run(cfg, tmp_path / "part", resume=True, env=ToyEnv(), controllers=CONTROLLERS,
                  session=roomy)
    full = run(cfg, tmp_path / "full", env=ToyEnv(), controllers=CONTROLLERS, session=rare)
    for a, b in zip(full["seeds"], resumed["seeds"], strict=True):
        assert {k: v for k, v in a.items() if k != "wall_s"} == \
               {k: v for k, v in b.items() if k != "wall_s"}


def test_without_checkpoints_a_stopped_run_is_tested_on_its_best_so_far(tmp_path):
    summary = run(CFG, tmp_path / "r", env=ToyEnv(), controllers=CONTROLLERS,
                  session=quiet(checkpoint_every=0, stop_after=2))
    assert not (tmp_path / "r" / "checkpoint.msgpack").exists()
    assert summary["stopped_early"] == {"evaluations": 2, "of": CFG.num_evals,
                                        "planned_env_steps_per_seed": CFG.total_steps}
    assert summary["env_steps_per_seed"] == 2 * CFG.steps_per_eval
    assert json.loads((tmp_path / "r" / "summary.json").read_text()) == summary
    rows = [json.loads(ln) for ln in (tmp_path / "r" / "metrics.jsonl").read_text().splitlines()]
    assert [r["eval"] for r in rows] == [1, 2]
    # the tested parameters are the best of the two periods run
    assert summary["seeds"][0]["best_eval_success"] == pytest.approx(
        max(r["eval_success"] for r in rows), abs=1e-4)
    assert 0 <= summary["seeds"][0]["test_success"] <= 1


def test_the_warm_up_ramp_limits_early_updates():
    cfg = dataclasses.replace(CFG, total_steps=400, eval_every=40)  # 1 iteration per period
    out = compiled_train(cfg)(seed_keys(cfg))
    updates = np.asarray(out.curves.updates)[0]
    stored = np.asarray(out.curves.env_steps)[0]
    # at most 5 |buffer| / batch per phase, and never more than the phase's 40
    expected = np.cumsum(np.minimum(40, np.where(stored >= 64, 5 * stored // 64, 0)))
    np.testing.assert_array_equal(updates, expected)


def test_restore_refuses_a_checkpoint_of_another_config(tmp_path):
    once = quiet(stop_after=1, checkpoint_every=1)
    run(CFG, tmp_path / "r", env=ToyEnv(), controllers=CONTROLLERS, session=once)
    other = dataclasses.replace(CFG, num_envs=4)
    with pytest.raises(ValueError, match="does not match this config"):
        run(other, tmp_path / "r", resume=True, env=ToyEnv(), controllers=CONTROLLERS,
            session=once)
    # the header alone gives the meta that a full restore gives
    from ddpgwb_jax import checkpoint

    path = tmp_path / "r" / "checkpoint.msgpack"
    payload_meta = checkpoint.serialization.msgpack_restore(checkpoint._payload(path)[0])["meta"]
    assert checkpoint.read_meta(path) == payload_meta and payload_meta["evals"] == 1
    assert checkpoint.verify(path) == payload_meta


@pytest.mark.slow
# Periods of 50 collect steps (one evaluation under way at a time), or of 5: each evaluation
# (10 steps) then rides along with the next two periods, two at once; checkpoints every 2
# periods, or every 5 so that both slots fill before the first.
@pytest.mark.parametrize("eval_every,checkpoint_every,periods", [(400, 2, 6), (40, 2, 6),
                                                                 (40, 5, 8)])
def test_overlapped_evaluation_writes_the_rows_of_separate_evaluations(
        tmp_path, eval_every, checkpoint_every, periods):
    """eval_overlap=on steps each period's test episodes with later periods' training envs;
    the learning curve, best actor and final test are those of evaluating after each period,
    also across checkpoints (where the evaluations under way finish on their own) and a resume."""
    cfg = dataclasses.replace(CFG, seeds=2, eval_every=eval_every,
                              total_steps=periods * eval_every)
    saving = quiet(checkpoint_every=checkpoint_every)
    off = run(dataclasses.replace(cfg, eval_overlap="off"), tmp_path / "off", env=ToyEnv(),
              controllers=CONTROLLERS, session=saving)
    on = dataclasses.replace(cfg, eval_overlap="on")
    trainer = make_train(on, ToyEnv(), CONTROLLERS)
    assert trainer.overlap and trainer.eval_slots == (1 if eval_every == 400 else 2)
    assert run(on, tmp_path / "on", env=ToyEnv(), controllers=CONTROLLERS,
               session=quiet(checkpoint_every=checkpoint_every, stop_after=3)) is None
    resumed = run(on, tmp_path / "on", resume=True, env=ToyEnv(), controllers=CONTROLLERS,
                  session=saving)
    assert [{k: v for k, v in s.items() if k != "wall_s"} for s in off["seeds"]] == \
           [{k: v for k, v in s.items() if k != "wall_s"} for s in resumed["seeds"]]

    def curve(name):
        text = (tmp_path / name / "metrics.jsonl").read_text()
        rows = [json.loads(ln) for ln in text.splitlines()]
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]

    assert len(curve("off")) == cfg.num_evals * cfg.seeds
    assert curve("on") == curve("off")
    assert len({r["eval_success"] for r in curve("off")}) > 2  # the curve is not flat


def test_a_state_too_big_for_the_device_fails_before_any_work(tmp_path, monkeypatch, capsys):
    from ddpgwb_jax import distributed
    from ddpgwb_jax.train import main

    monkeypatch.setattr(distributed, "device_bytes_limit", lambda: 10_000)
    with pytest.raises(ValueError, match=r"the training state needs 0\.0 GB per device, more "
                                         r"than the 0\.0 GB JAX may use"):
        run(CFG, tmp_path / "r", env=ToyEnv(), controllers=CONTROLLERS, session=quiet())
    assert not (tmp_path / "r").exists()
    # the CLI: one line, exit 2, no run directory
    assert main(["preset=quick", f"run_dir={tmp_path / 'q'}", "progress=false"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "lower agent.buffer_size or seeds" in err[0]
    assert not (tmp_path / "q").exists()
