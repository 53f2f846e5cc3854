"""Seeds sharded over several devices give the single-device results, seed for seed."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # MJX physics, rendering or compiles: minutes on a CPU


def test_sharded_seeds_match_one_device(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.run([sys.executable, "-m", "tests.sharded_run", str(tmp_path)],
                          capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["num_devices"] == 4
    assert result["devices"] == {"all": 4, "1": 1}
    assert result["same_counts"]
    # one seed per device vs four seeds batched on one: float rounding only, amplified over the
    # period's updates (measured 4.8e-4; see test_train); another seed's weights differ by O(1)
    assert result["max_param_diff"] < 2e-3


def test_two_processes_match_one(tmp_path):
    """jax.distributed with 2 CPU processes x 2 devices = one process with 4 devices."""
    import socket

    import jax
    import numpy as np

    from ddpgwb_jax import checkpoint
    from ddpgwb_jax.training import make_train, seed_keys
    from tests.multiprocess_run import RUN_CFG
    from tests.test_train import CONTROLLERS
    from tests.toy_env import ToyEnv

    root = str(Path(__file__).resolve().parents[1])
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    procs = []
    for pid in range(2):
        env = {**os.environ, "PYTHONPATH": root, "DDPGWB_COORDINATOR": f"127.0.0.1:{port}",
               "DDPGWB_NUM_PROCESSES": "2", "DDPGWB_PROCESS_ID": str(pid)}
        procs.append(subprocess.Popen([sys.executable, "-m", "tests.multiprocess_run",
                                       str(tmp_path / "mp")], env=env, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True))
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-2000:]
    info = [json.loads(o.strip().splitlines()[-1]) for o, _ in outs]
    assert [i["process"] for i in info] == [0, 1]
    assert all(i["processes"] == 2 and i["devices"] == 4 and i["local"] == 2 for i in info)

    # the same config in one process with as many devices (one seed per device in both)
    env = {**os.environ, "PYTHONPATH": root}
    one = subprocess.run([sys.executable, "-m", "tests.multiprocess_run", str(tmp_path / "one"),
                          "4"], env=env, capture_output=True, text=True, timeout=600)
    assert one.returncode == 0, one.stderr[-2000:]
    ref = json.loads((tmp_path / "one" / "summary.json").read_text())
    assert ref["devices"] == 4
    mp = json.loads((tmp_path / "mp" / "summary.json").read_text())
    assert mp["devices"] == 4  # every device of both processes
    for a, b in zip(mp["seeds"], ref["seeds"], strict=True):
        assert a["seed"] == b["seed"]
        assert abs(a["test_success"] - b["test_success"]) <= 0.02
        assert abs(a["train_success"] - b["train_success"]) <= 0.02
    rows = [(tmp_path / d / "metrics.jsonl").read_text().splitlines() for d in ("mp", "one")]
    assert len(rows[0]) == len(rows[1]) == 4 * RUN_CFG.num_evals  # written once, not per process
    template = jax.eval_shape(jax.vmap(make_train(RUN_CFG, ToyEnv(), CONTROLLERS).init),
                              seed_keys(RUN_CFG))
    states = [checkpoint.restore(tmp_path / d / "policy.msgpack", template.best_actor_params)[0]
              for d in ("mp", "one")]
    diff = max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
               for a, b in zip(*map(jax.tree.leaves, states), strict=True))
    assert diff < 1e-5
