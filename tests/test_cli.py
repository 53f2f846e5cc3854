"""Command-line parsing of the demo rollout: typed key=value overrides and one-line errors."""

import subprocess
import sys

import pytest

from ddpgwb_jax.rollout import RolloutConfig, parse_args


def test_overrides_are_typed():
    cfg = parse_args(["task=cup_cup", "num_envs=8", "steps=5", "seed=3", "policy=random"])
    assert cfg == RolloutConfig(task="cup_cup", num_envs=8, steps=5, seed=3, policy="random")


@pytest.mark.parametrize(
    "argv, message",
    [
        (["tsak=stacking"], "unknown key 'tsak'; valid keys: task, policy, num_envs, steps, seed"),
        (["policy=learned"], "valid policies: default, base0, base1, precise, random"),
        (["steps=many"], "bad value 'many' for steps: expected a whole number"),
        (["task=pouring"], "unknown task 'pouring'; valid tasks: stacking, block_cup, cup_cup"),
        (["stacking"], "expected key=value"),
        (["num_envs=0"], "must be positive"),
    ],
)
def test_bad_arguments_name_the_valid_choices(argv, message):
    with pytest.raises(ValueError, match=message):
        parse_args(argv)


def test_cli_error_is_one_line_and_nonzero():
    proc = subprocess.run(
        [sys.executable, "-m", "ddpgwb_jax.rollout", "task=pouring"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    assert lines == ["rollout: error: unknown task 'pouring'; valid tasks: stacking, block_cup, "
                     "cup_cup"]
    assert proc.stdout == ""
