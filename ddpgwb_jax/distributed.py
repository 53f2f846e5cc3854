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
from jax.sharding import Mesh, NamedSharding, PartitionSpec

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


def seed_sharding(cfg, devices: str = "all") -> NamedSharding:
    """Shards the leading seed axis over the local devices (all, or `devices` of them).

    Seeds never interact, so each device runs its share of seeds with no communication. The
    device count used is the largest that divides the number of seeds. Under jax.distributed
    (several processes) the mesh spans every process's devices, which must divide the seeds.
    """
    if jax.process_count() > 1:
        every = jax.devices()
        if cfg.seeds % len(every):
            raise ValueError(f"seeds ({cfg.seeds}) must be a multiple of the {len(every)} "
                             f"devices of the {jax.process_count()} processes")
        return NamedSharding(Mesh(np.array(every), ("seed",)), PartitionSpec("seed"))
    available = jax.local_devices()
    wanted = len(available) if devices == "all" else min(int(devices), len(available))
    n = max(d for d in range(1, wanted + 1) if cfg.seeds % d == 0)
    return NamedSharding(Mesh(np.array(available[:n]), ("seed",)), PartitionSpec("seed"))


def device_bytes_limit() -> int | None:
    """Bytes JAX may allocate on the first local device (None where it does not say: CPU)."""
    stats = jax.local_devices()[0].memory_stats()
    return stats.get("bytes_limit") if stats else None


def check_fits(abstract, devices: int) -> None:
    """Raises ValueError (one line) when the training state alone exceeds a device's memory.

    The state (replay buffers above all: an image transition takes ~99.5 kB) is split evenly
    over the devices that hold the seeds.
    """
    limit = device_bytes_limit()
    need = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(abstract)) / devices
    if limit and need > limit:
        raise ValueError(
            f"the training state needs {need / 1e9:.1f} GB per device, more than the "
            f"{limit / 1e9:.1f} GB JAX may use on this {card()}; lower "
            "agent.buffer_size or seeds, or let JAX take more of the card "
            "(XLA_PYTHON_CLIENT_MEM_FRACTION, 0.75 by default)")
