"""Run as one of several processes (jax.distributed over CPU, 2 devices each): 4 toy seeds.

  python -m tests.multiprocess_run <out dir> [devices per process]

The launch comes from DDPGWB_COORDINATOR / DDPGWB_NUM_PROCESSES / DDPGWB_PROCESS_ID, as for the
training CLI; without them it is one process. Used by test_sharding.py, which compares the files
process 0 writes with those of one process with as many devices.
"""

import os
import sys

if __name__ == "__main__":  # (test_sharding imports RUN_CFG from here)
    DEVICES = sys.argv[2] if len(sys.argv) > 2 else "2"  # per process
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + f" --xla_force_host_platform_device_count={DEVICES}")
    os.environ["JAX_PLATFORMS"] = "cpu"

import dataclasses  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

from ddpgwb_jax import distributed  # noqa: E402
from ddpgwb_jax.config import Session  # noqa: E402
from ddpgwb_jax.runner import run  # noqa: E402
from tests.test_train import CFG, CONTROLLERS  # noqa: E402
from tests.toy_env import ToyEnv  # noqa: E402

RUN_CFG = dataclasses.replace(CFG, seeds=4, total_steps=400)  # one period
SESSION = Session(progress=False, checkpoint_every=1)


def main(out: Path) -> None:
    distributed.maybe_initialize()
    run(RUN_CFG, out, env=ToyEnv(), controllers=CONTROLLERS, session=SESSION)
    print(json.dumps({"process": jax.process_index(), "processes": jax.process_count(),
                      "devices": jax.device_count(), "local": jax.local_device_count()}))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
