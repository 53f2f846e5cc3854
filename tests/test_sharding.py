"""Seeds sharded over several devices give the single-device results, seed for seed."""

import json
import os
import subprocess
import sys
from pathlib import Path


def test_sharded_seeds_match_one_device(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.run([sys.executable, "-m", "tests.sharded_run", str(tmp_path)],
                          capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["num_devices"] == 4
    assert result["devices"] == {"all": 4, "1": 1}
    assert result["same_counts"]
    # one seed per device vs four seeds batched on one: float rounding only (see test_train)
    assert result["max_param_diff"] < 1e-5
