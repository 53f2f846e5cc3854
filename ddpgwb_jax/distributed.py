r"""Multi-host runs through JAX's own multi-process runtime (`jax.distributed`).

Every host runs the same command; the seeds are sharded over all hosts' devices and nothing is
exchanged between seeds, so the only traffic is the small per-evaluation records (and the state at
checkpoints) gathered to write the run's files, which process 0 alone writes. Launch settings come
from the environment, not the run's config, so a run resumes under any launch:

  DDPGWB_COORDINATOR=host0:12355 DDPGWB_NUM_PROCESSES=2 DDPGWB_PROCESS_ID=<0 or 1> \
      python -m ddpgwb_jax.train task=stacking seeds=16 run_dir=/shared/runs/s16

`DDPGWB_DISTRIBUTED=auto` instead lets JAX detect the cluster (SLURM, Open MPI, Kubernetes...).
"""

import os

import jax
import numpy as np
from jax.experimental import multihost_utils

ENV_VARS = ("DDPGWB_COORDINATOR", "DDPGWB_NUM_PROCESSES", "DDPGWB_PROCESS_ID")


def card() -> str:
    """The name of the first device's card (e.g. "NVIDIA H100 80GB HBM3"; "cpu" on the CPU)."""
    dev = jax.devices()[0]
    return getattr(dev, "device_kind", dev.platform)


def maybe_initialize() -> bool:
    """Starts jax.distributed when the environment asks for it; returns whether it did.

    Raises:
      ValueError: some but not all of the DDPGWB_* launch variables are set, or bad numbers.
    """
    given = {k: os.environ.get(k, "") for k in ENV_VARS}
    if os.environ.get("DDPGWB_DISTRIBUTED", "") == "auto":
        _cpu_collectives()
        jax.distributed.initialize()
        return True
    if not any(given.values()):
        return False
    missing = [k for k, v in given.items() if not v]
    if missing:
        raise ValueError(
            f"multi-process launch needs {', '.join(ENV_VARS)}; {missing[0]} is not set")
    try:
        num, pid = int(given["DDPGWB_NUM_PROCESSES"]), int(given["DDPGWB_PROCESS_ID"])
    except ValueError:
        raise ValueError("DDPGWB_NUM_PROCESSES and DDPGWB_PROCESS_ID must be integers") from None
    if not 0 <= pid < num:
        raise ValueError(f"DDPGWB_PROCESS_ID {pid} outside 0..{num - 1}")
    _cpu_collectives()
    jax.distributed.initialize(given["DDPGWB_COORDINATOR"], num_processes=num, process_id=pid)
    return True


def _cpu_collectives() -> None:
    # CPU processes gather their records through gloo (GPUs use NCCL by themselves)
    if os.environ.get("JAX_PLATFORMS", "") == "cpu":
        jax.config.update("jax_cpu_collectives_implementation", "gloo")


def is_main() -> bool:
    """Whether this process writes the run's files (process 0)."""
    return jax.process_index() == 0


def to_host(tree):
    """Host numpy copy of a pytree of arrays, gathering shards held by other processes."""

    def fetch(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return np.asarray(multihost_utils.process_allgather(x, tiled=True))
        return np.asarray(jax.device_get(x))

    return jax.tree.map(fetch, tree)


def to_devices(tree, sharding):
    """Places host values (identical on every process) onto a possibly multi-process sharding."""
    if sharding.is_fully_addressable:
        return jax.device_put(tree, sharding)

    def put(x):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            impl = jax.random.key_impl(x)
            data = jax.device_put(np.asarray(jax.random.key_data(x)), sharding)
            return jax.jit(lambda d: jax.random.wrap_key_data(d, impl=impl),
                           out_shardings=sharding)(data)
        return jax.device_put(np.asarray(x), sharding)

    return jax.tree.map(put, tree)
