"""Time a resumed image run's re-render: every frame of the state rendered again from its qpos.

An image run's checkpoint leaves its frames out (`training.frame_codec`); a resumed run renders
them again before it continues, with the runner's own `jit(vmap(restore_frames))`. This builds
the saved form of the paper's image run (`--seeds` seeds vmapped, a buffer of 1e5 per seed, two
views of 128 x 128), fills every qpos it keeps with reset states of the task (as many distinct
ones as `--distinct`, tiled), and times the restore: the first call (compiling included) and the
best of `--reps` more, each to the last frame on the device.

  python benchmarks/rerender.py --out results/benchmarks/rerender.json     # the paper's run
  python benchmarks/rerender.py --buffer 1000 --image-size 16 --seeds 2    # a CPU smoke run
"""

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from ddpgwb_jax import _xla, provenance  # noqa: E402

_xla.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from ddpgwb_jax.config import resolve  # noqa: E402
from ddpgwb_jax.names import TASK_NAMES  # noqa: E402
from ddpgwb_jax.training import make_env_and_controllers, make_train, seed_keys  # noqa: E402

# the paper's image run, as experiments/images.py trains it (its buffer: --buffer)
PAPER_IMAGE = ("obs=image", "total_steps=400000", "update_ratio=0.5")


def saved_state(trainer, cfg, distinct: int):
    """(saved form of the run, frames left out; how many qpos rows it keeps).

    Every kept qpos is one of `distinct` reset states of the task; the rest is zeros.
    """
    abstract = jax.eval_shape(jax.vmap(trainer.init), seed_keys(cfg))
    saved = jax.eval_shape(jax.vmap(trainer.strip_frames), abstract)
    env = make_env_and_controllers(cfg)[0]  # the run's own env
    resets = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), distinct))
    pool = resets.data.qpos  # [distinct, nq]
    nq = pool.shape[-1]

    def is_qpos(path, x):
        return ("qpos" in jax.tree_util.keystr(path) and x.shape[-1:] == (nq,)
                and jnp.issubdtype(x.dtype, jnp.floating))

    def fill(path, x):
        if is_qpos(path, x):
            rows = int(np.prod(x.shape[:-1]))
            tiled = jnp.tile(pool, (-(-rows // distinct), 1))[:rows]
            return tiled.reshape(x.shape).astype(x.dtype)
        return jnp.zeros(x.shape, x.dtype)

    rows = sum(int(np.prod(x.shape[:-1]))
               for path, x in jax.tree_util.tree_flatten_with_path(saved)[0] if is_qpos(path, x))
    return jax.jit(lambda: jax.tree_util.tree_map_with_path(fill, saved))(), rows


def frame_bytes(tree) -> int:
    return int(sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(tree)
                   if x.dtype == jnp.uint8 and x.ndim >= 4))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="stacking", choices=TASK_NAMES)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--buffer", type=int, default=100000, help="replay capacity per seed")
    p.add_argument("--image-size", type=int, default=128)
    p.add_argument("--distinct", type=int, default=1024, help="distinct reset states tiled")
    p.add_argument("--reps", type=int, default=2, help="timed restores after the first")
    p.add_argument("--out", default="", help="JSON file to write (none: print only)")
    args = p.parse_args(argv)
    if min(args.seeds, args.buffer, args.image_size, args.distinct, args.reps) < 1:
        p.error("--seeds, --buffer, --image-size, --distinct and --reps must be positive")
    out = Path(args.out) if args.out else None
    if out is not None and not out.parent.is_dir():
        p.error(f"output folder {out.parent} does not exist")
    cfg = resolve([f"task={args.task}", *PAPER_IMAGE, f"agent.buffer_size={args.buffer}",
                   f"image_size={args.image_size}", f"seeds={args.seeds}"])
    trainer = make_train(cfg)
    saved, states = saved_state(trainer, cfg, args.distinct)
    jax.block_until_ready(saved)
    restore = jax.jit(jax.vmap(trainer.restore_frames))
    t = time.perf_counter()
    state = jax.block_until_ready(restore(saved))
    first = time.perf_counter() - t
    frames = frame_bytes(state)
    del state
    times = []
    for _ in range(args.reps):
        t = time.perf_counter()
        jax.block_until_ready(restore(saved))
        times.append(time.perf_counter() - t)
    row = {"task": args.task, "seeds": args.seeds, "buffer_per_seed": cfg.buffer_capacity,
           "image_size": args.image_size, "frame_bytes": frames, "qpos_rows": states,
           "first_s": round(first, 2), "best_s": round(min(times), 2),
           "times_s": [round(x, 2) for x in times]}
    print(f"| task | seeds | buffer per seed | frames (GB) | first restore, compiling "
          f"included (s) | best of {args.reps} (s) |\n|---|---|---|---|---|---|\n"
          f"| {args.task} | {args.seeds} | {cfg.buffer_capacity:,} | {frames / 1e9:.2f} | "
          f"{first:.1f} | {min(times):.1f} |")
    if out is not None:
        out.write_text(json.dumps({**provenance.stamp(), "rows": [row]}, indent=1) + "\n")
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
