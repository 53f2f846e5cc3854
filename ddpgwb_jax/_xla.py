"""Process-level XLA settings for command-line entry points (never imported by library code).

XLA:CPU runs MJX's many small kernels far slower than it needs to unless fast math is on; with
the "honor" flags NaN/Inf/division/functions keep IEEE behaviour, and physics stays within 1e-7 of
MuJoCo C. The flags touch the CPU backend only, so they are harmless on a GPU host. They must be
set before `jax` is first imported, hence a module with no imports of its own.
"""

import os
import sys

CPU_FAST_MATH_FLAGS = (
    "--xla_cpu_enable_fast_math=true",
    "--xla_cpu_fast_math_honor_nans=true",
    "--xla_cpu_fast_math_honor_infs=true",
    "--xla_cpu_fast_math_honor_division=true",
    "--xla_cpu_fast_math_honor_functions=true",
)


def configure(cache_dir: str | None = None) -> None:
    """Adds the CPU fast-math flags to XLA_FLAGS and turns on the persistent compile cache.

    Args:
      cache_dir: where compiled programs are cached across processes; defaults to
        `$DDPGWB_CACHE` or `~/.cache/ddpgwb_jax/xla`.
    """
    if "jax" in sys.modules:
        return  # Too late to change XLA flags; leave the process as it is.
    flags = os.environ.get("XLA_FLAGS", "")
    missing = [f for f in CPU_FAST_MATH_FLAGS if f.split("=")[0] not in flags]
    os.environ["XLA_FLAGS"] = " ".join([flags, *missing]).strip()
    cache_dir = cache_dir or os.environ.get(
        "DDPGWB_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "ddpgwb_jax", "xla")
    )
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", cache_dir)
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
