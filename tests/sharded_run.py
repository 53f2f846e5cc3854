"""Run as a script with 4 forced CPU devices: 4 toy seeds sharded over 4 devices vs on one.

Prints one JSON line: the devices each run used, the largest parameter difference after one
evaluation period, and whether the counters agree. Used by test_sharding.py.
"""

import os
import sys

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_force_host_platform_device_count=4")
os.environ["JAX_PLATFORMS"] = "cpu"

import dataclasses  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

from ddpgwb_jax import checkpoint  # noqa: E402
from ddpgwb_jax.config import Session  # noqa: E402
from ddpgwb_jax.runner import run, seed_sharding  # noqa: E402
from ddpgwb_jax.training import make_train, seed_keys  # noqa: E402
from tests.test_train import CFG, CONTROLLERS  # noqa: E402
from tests.toy_env import ToyEnv  # noqa: E402


def main(out: Path) -> None:
    cfg = dataclasses.replace(CFG, seeds=4)
    states, used = {}, {}
    template = jax.eval_shape(jax.vmap(make_train(cfg, ToyEnv(), CONTROLLERS).init),
                              seed_keys(cfg))
    for devices in ("all", "1"):
        session = Session(progress=False, stop_after=1, checkpoint_every=1, devices=devices)
        used[devices] = int(seed_sharding(cfg, devices).mesh.devices.size)
        run(cfg, out / devices, env=ToyEnv(), controllers=CONTROLLERS, session=session)
        states[devices], _ = checkpoint.restore(out / devices / "checkpoint.msgpack", template)
    diff = max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
               for a, b in zip(jax.tree.leaves(states["all"].agent),
                               jax.tree.leaves(states["1"].agent), strict=True))
    same_counts = all(int(np.all(np.asarray(getattr(states["all"], k)) ==
                                 np.asarray(getattr(states["1"], k))))
                      for k in ("env_steps", "episodes", "successes", "evals"))
    print(json.dumps({"devices": used, "max_param_diff": diff, "same_counts": same_counts,
                      "num_devices": jax.device_count()}))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
