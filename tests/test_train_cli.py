"""The train CLI: presets, typed dotted overrides, and one-line errors before any work."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ddpgwb_jax import checkpoint
from ddpgwb_jax.config import (
    AgentConfig,
    Session,
    TrainConfig,
    from_dict,
    resolve,
    resolve_run,
    to_dict,
)
from ddpgwb_jax.train import parse_args


def test_preset_first_then_overrides_whatever_the_order():
    cfg = resolve(["num_envs=2", "preset=paper", "agent.bc_lambda=0.05",
                   "agent.controllers=[base0,base1]", "agent.target_actor=false"])
    assert cfg.num_envs == 2 and cfg.collect_steps == 100 and cfg.preset == "paper"
    assert cfg.agent == AgentConfig(bc_lambda=0.05, controllers=("base0", "base1"),
                                    target_actor=False)
    assert from_dict(json.loads(json.dumps(to_dict(cfg)))) == cfg
    # a config saved before a key was retired reads back without it
    assert from_dict({**json.loads(json.dumps(to_dict(cfg))), "render_slots": 16}) == cfg
    with pytest.raises(TypeError):  # any other unknown key is an error
        from_dict({**to_dict(cfg), "render_slot": 16})
    # configs saved when they also held the session's settings read back without them
    assert from_dict({**json.loads(json.dumps(to_dict(cfg))), "progress": False,
                      "stop_after": 3, "devices": "all"}) == cfg


def test_an_algorithm_starts_from_its_own_defaults():
    """Residual RL burns its critic in for 5% of the run (agent.actor_delay) unless the user
    says otherwise; the preset comes first, the algorithm's defaults next, the user's last."""
    assert resolve(["algo=residual"]).agent.actor_delay == 10_000
    assert resolve(["algo=residual", "total_steps=1000000"]).agent.actor_delay == 50_000
    assert resolve(["agent.actor_delay=5", "algo=residual"]).agent.actor_delay == 5
    quick = resolve(["algo=residual", "preset=quick"])
    assert quick.num_envs == 16 and quick.agent.actor_delay == 9600 // 20
    assert resolve(["algo=ddpgwb"]).agent.actor_delay == 0


def test_a_task_module_imports_on_its_own():
    """Loading a task first (as HER's goal lookup does) must not meet the env package half-built."""
    code = ("from ddpgwb_jax.agent.her import goal_offset; goal_offset('stacking'); "
            "from ddpgwb_jax.envs import TASKS; print(sorted(TASKS))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "stacking" in out.stdout


def test_session_settings_are_apart_from_the_run_config():
    cfg, session = resolve_run(["task=cup_cup", "progress=false", "stop_after=2",
                                "checkpoint_every=3", "devices=1", "run_dir=runs/x"])
    assert cfg == resolve(["task=cup_cup"])  # nothing of the session in what the run computes
    assert session == Session(run_dir="runs/x", progress=False, checkpoint_every=3,
                              stop_after=2, devices="1")
    assert "progress" not in to_dict(cfg) and "checkpoint_every" not in to_dict(cfg)
    # a preset may set session defaults too (quick checkpoints every 2 evaluations)
    assert resolve_run(["preset=quick"])[1].checkpoint_every == 2
    with pytest.raises(ValueError, match="'progress=false' is a session setting"):
        resolve(["progress=false"])


def test_derived_sizes_follow_the_paper_schedule():
    cfg = resolve(["preset=paper"])
    assert (cfg.steps_per_iter, cfg.updates_per_iter, cfg.iters_per_eval) == (100, 100, 30)
    assert cfg.num_evals * cfg.steps_per_eval == 201_000 and cfg.buffer_capacity == 201_000
    fast = resolve([])
    assert fast.updates_per_iter == fast.steps_per_iter == 120  # one update per env step
    # a period is exactly 30 episodes' worth of steps, and as many collect steps as an episode
    assert fast.steps_per_eval == 3000 and fast.iters_per_eval * fast.collect_steps == 100
    wide = resolve(["preset=wide"])
    assert wide.updates_per_iter == wide.steps_per_iter == 200
    assert wide.steps_per_eval == 3000 and wide.num_evals == 67


@pytest.mark.parametrize(
    "argv, message",
    [
        (["tsak=stacking"], "unknown key 'tsak'; valid keys: task, algo, preset"),
        (["agent.lr=1"], "unknown key 'agent.lr'; valid keys: .*agent.actor_lr"),
        (["seeds=five"], "bad value 'five' for seeds: expected a whole number"),
        (["total_steps=2.5"], "bad value '2.5' for total_steps: expected a whole number"),
        (["agent.mixed_q=maybe"], "bad value 'maybe' for agent.mixed_q: expected true or false"),
        (["task=pouring"], "unknown task 'pouring'; valid tasks: stacking, block_cup, cup_cup"),
        (["preset=huge"], "unknown preset 'huge'; valid presets: fast, wide, paper, quick"),
        (["agent.controllers=[base0,base9]"], "unknown controller 'base9'; valid controllers"),
        (["seeds=0"], "seeds must be a positive integer"),
        (["test_episodes=150"], "must be a multiple of eval_episodes"),
        (["stacking"], "expected key=value"),
        (["eval_overlap=maybe"], "unknown eval_overlap 'maybe'; valid: auto, on, off"),
        (["checkpoint_every=-1"], r"checkpoint_every must be >= 0 \(0: no checkpoints\)"),
        (["devices=two"], "devices must be 'all' or a positive count"),
        (["stop_after=-1"], "stop_after and stop_after_s must be >= 0"),
        (["progres=false"], "unknown key 'progres'; valid keys: .*progress, checkpoint_every"),
        (["agent.net_dtype=half"], "unknown agent.net_dtype 'half'; valid: float32, bfloat16"),
        (["obs=image", "agent.image_dtype=float16"],
         "unknown agent.image_dtype 'float16'; valid: float32, bfloat16"),
        (["obs=image", "agent.conv_impl=cudnn"],
         "unknown agent.conv_impl 'cudnn'; valid: xla, taps, taps_dk_conv, pallas, pallas_dot, "
         "s2d, s2d4"),
    ],
)
def test_bad_arguments_name_the_valid_choices(argv, message):
    with pytest.raises(ValueError, match=message):
        resolve_run(argv)


def test_run_directories_are_checked(tmp_path):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x").write_text("")
    with pytest.raises(ValueError, match="is not empty; pass resume="):
        parse_args([f"run_dir={tmp_path / 'busy'}"])
    with pytest.raises(FileNotFoundError, match="not a run directory"):
        parse_args([f"resume={tmp_path / 'missing'}"])
    with pytest.raises(ValueError, match="continues a run with its saved config"):
        (tmp_path / "r").mkdir()
        (tmp_path / "r" / "config.json").write_text(json.dumps(to_dict(TrainConfig())))
        checkpoint.save(tmp_path / "r" / "checkpoint.msgpack", {"x": np.zeros(3)}, {"evals": 1})
        parse_args([f"resume={tmp_path / 'r'}", "seeds=3"])
    with pytest.raises(ValueError, match="continues a run with its saved config"):
        parse_args([f"resume={tmp_path / 'r'}", f"run_dir={tmp_path / 'other'}"])
    cfg, session, run_dir, resuming = parse_args([f"resume={tmp_path / 'r'}", "progress=false",
                                                  "checkpoint_every=2"])
    assert resuming and run_dir == tmp_path / "r" and cfg == TrainConfig()
    assert session.progress is False and session.checkpoint_every == 2
    # a run split with stop_after= or stop_after_s=: resuming goes to the end, or to this
    # session's own stop (an older config.json that saved its stop changes nothing)
    saved = {**to_dict(TrainConfig()), "stop_after": 2, "stop_after_s": 500.0}
    (tmp_path / "r" / "config.json").write_text(json.dumps(saved))
    session = parse_args([f"resume={tmp_path / 'r'}"])[1]
    assert session.stop_after == 0 and session.stop_after_s == 0
    assert parse_args([f"resume={tmp_path / 'r'}", "stop_after=5"])[1].stop_after == 5
    assert parse_args([f"resume={tmp_path / 'r'}", "stop_after_s=90"])[1].stop_after_s == 90
    with pytest.raises(ValueError, match="stop_after and stop_after_s must be >= 0"):
        parse_args([f"resume={tmp_path / 'r'}", "stop_after_s=-1"])
    # a run trained with controllers passed to runner.run: the CLI would rebuild other ones
    (tmp_path / "r" / "custom_parts.json").write_text("{}")
    with pytest.raises(ValueError, match="base controllers passed to runner.run.*from Python"):
        parse_args([f"resume={tmp_path / 'r'}"])


def test_default_run_directory_needs_no_existing_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a fresh checkout has no runs/ yet
    cfg, session, run_dir, resuming = parse_args(["preset=quick"])
    assert run_dir.parent == Path("runs") and not resuming
    with pytest.raises(FileNotFoundError, match="parent folder of run_dir does not exist"):
        parse_args(["run_dir=missing/run"])


def test_cli_error_is_one_line_nonzero_and_writes_nothing(tmp_path):
    run_dir = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "ddpgwb_jax.train", f"run_dir={run_dir}", "agent.tau=2"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip().splitlines() == [
        "train: error: agent.tau must lie in (0, 1]; agent.gamma and agent.epsilon_start in "
        "[0, 1]"]
    assert not run_dir.exists()


def test_the_closing_line_compares_with_the_base_controller():
    from ddpgwb_jax.train import closing_line

    line = closing_line(resolve(["task=stacking"]),
                        {"test_success_mean": 0.4567, "env_steps_per_seed": 6144})
    assert line.startswith("ddpgwb on stacking: 45.7% test success after 6,144 env steps")
    assert "base controller" in line and "paper's budget" in line


def test_the_closing_line_says_when_the_cells_had_another_line_search():
    from ddpgwb_jax.train import closing_line

    summary = {"test_success_mean": 0.5, "env_steps_per_seed": 201000}
    assert "line search" not in closing_line(resolve(["task=cup_cup"]), summary)
    line = closing_line(resolve(["task=cup_cup", "ls_iterations=6"]), summary)
    assert line.endswith("(those cells with the scene's line search)")


def test_the_closing_line_of_a_pad_gap_run_reads_the_pad_gap_cells():
    from ddpgwb_jax.train import closing_line

    cell = Path(__file__).resolve().parents[1] / "results" / "pad_gap" / "stacking" / "base"
    gap = json.loads((cell / "seed0.json").read_text())
    line = closing_line(resolve(["task=stacking", "pad_gap=0.02"]),
                        {"test_success_mean": 0.9, "env_steps_per_seed": 201000})
    assert f"its base controller tests at {gap['test']['test_success']:.1%} (1 seed)" in line
