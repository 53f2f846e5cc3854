"""Bad input to the CLIs is refused in one line, with status 2, before anything compiles."""

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ddpgwb_jax import checkpoint
from ddpgwb_jax.config import TrainConfig, resolve, resolve_run, to_dict
from ddpgwb_jax.evaluate import main as evaluate_main
from ddpgwb_jax.names import POLICY_FILE
from ddpgwb_jax.train import Finished, check_host, parse_args
from ddpgwb_jax.train import main as train_main

ROOT = Path(__file__).resolve().parents[1]


def _run_dir(path: Path, seeds: int = 1, **files) -> Path:
    path.mkdir(parents=True)
    cfg = resolve([f"seeds={seeds}"])
    (path / "config.json").write_text(json.dumps(to_dict(cfg)))
    for name, text in files.items():
        (path / name.replace("_json", ".json").replace("_jsonl", ".jsonl")).write_text(text)
    return path


def _one_line_error(capsys, status: int, *words: str) -> str:
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err
    return err


def test_cpu_refuses_a_batch_that_stalls_xla():
    with pytest.raises(ValueError, match="200 envs in one MJX batch stall XLA:CPU.*preset=fast"):
        check_host(resolve(["preset=wide"]))
    with pytest.raises(ValueError, match="3 x 30|90 envs"):
        check_host(resolve(["seeds=3"]))
    check_host(resolve(["seeds=2"]))  # 60 envs run


def test_more_devices_than_the_host_has_is_an_error():
    with pytest.raises(ValueError, match="devices=64, but this host has 1"):
        check_host(*resolve_run(["devices=64"]))


def test_integers_accept_whole_number_literals():
    assert resolve(["total_steps=2e5"]).total_steps == 200_000
    assert resolve(["total_steps=200_000"]).total_steps == 200_000


def test_unwritable_or_file_run_dirs_are_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("")
    t0 = time.perf_counter()
    _one_line_error(capsys, train_main([f"run_dir={f}"]), "is a file, not a directory")
    _one_line_error(capsys, train_main([f"run_dir={f}/sub"]), "is a file")
    _one_line_error(capsys, train_main(["run_dir=/sys/ddpgwb_run"]), "cannot write in /sys")
    assert time.perf_counter() - t0 < 5


def test_a_damaged_checkpoint_is_named_before_any_work(tmp_path, capsys):
    run_dir = _run_dir(tmp_path / "r")
    ckpt = run_dir / "checkpoint.msgpack"
    checkpoint.save(ckpt, {"x": np.arange(1000.0)}, {"evals": 1, "wall_s": 1.0})
    assert checkpoint.verify(ckpt)["evals"] == 1
    data = ckpt.read_bytes()
    ckpt.write_bytes(data[: len(data) // 2])  # truncated
    _one_line_error(capsys, train_main([f"resume={run_dir}"]),
                    f"checkpoint {ckpt} is damaged")
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0xFF  # one corrupt byte
    ckpt.write_bytes(bytes(flipped))
    with pytest.raises(ValueError, match="is damaged: its length or checksum does not match"):
        checkpoint.verify(ckpt)


def test_a_run_killed_before_its_first_checkpoint_starts_again(tmp_path, capsys):
    run_dir = _run_dir(tmp_path / "r", metrics_jsonl='{"eval": 1}\n')
    cfg, session, got, resuming = parse_args([f"run_dir={run_dir}"])
    assert got == run_dir and not resuming  # the same command starts it again
    _one_line_error(capsys, train_main([f"resume={run_dir}"]),
                    "no checkpoint", "start it again with its original command")
    (run_dir / "notes.txt").write_text("mine")  # a file the run did not write
    with pytest.raises(ValueError, match="is not empty"):
        parse_args([f"run_dir={run_dir}"])


def test_resuming_a_finished_run_does_nothing(tmp_path, capsys):
    run_dir = _run_dir(tmp_path / "r", summary_json=json.dumps({"test_success_mean": 0.9}))
    with pytest.raises(Finished):
        parse_args([f"resume={run_dir}"])
    assert train_main([f"resume={run_dir}"]) == 0
    assert "has finished (test success 90.00%); nothing to resume" in capsys.readouterr().out


def test_evaluate_checks_the_policy_seed_before_the_table(tmp_path, capsys):
    run_dir = _run_dir(tmp_path / "r", seeds=1)
    (run_dir / POLICY_FILE).write_bytes(b"")
    status = evaluate_main([f"policy={run_dir}", "policy_seed=3"])
    out, err = capsys.readouterr()
    assert status == 2 and "|" not in out  # no half-printed table
    assert err.strip() == ("evaluate: error: policy_seed=3 is outside the run's 1 seed(s): "
                           "valid 0..0")
    _one_line_error(capsys, evaluate_main([f"policy={tmp_path / 'none'}"]), "unknown policy")


@pytest.mark.parametrize("word", ["--help", "-h", "help"])
def test_help_lists_settings_with_defaults_and_descriptions(word, capsys):
    assert train_main([word]) == 0
    out = capsys.readouterr().out
    assert "agent.bc_lambda=0.02" in out and "weight of Q in the actor loss" in out
    assert "preset=quick" in out and "examples:" in out
    assert len([ln for ln in out.splitlines() if "=" in ln]) >= len(
        [f for f in TrainConfig.__dataclass_fields__]) - 1
    assert evaluate_main([word]) == 0


def test_importing_the_envs_prints_nothing():
    out = subprocess.run([sys.executable, "-c", "import ddpgwb_jax.envs, ddpgwb_jax.render"],
                         capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout == "" and "warp" not in out.stderr.lower()
