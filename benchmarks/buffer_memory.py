"""Replay-buffer bytes per transition, state and image policies, from the trainer's own state.

Shapes come from `jax.eval_shape` of the trainer's init (nothing is allocated or compiled), so
the figures are exactly what a run holds (for images: the frame slots, the ring of truncated
episodes' last frames and the state transition), for the paper's image run (a buffer of 1e5 per
seed, 100-step episodes). "Largest buffer" is how many transitions of one seed fit in 80 GB
(10^9 bytes) of card memory, ignoring the networks and the envs (small beside it).

The checkpoint rows are the paper's whole image run (`--seeds` seeds vmapped, as the runner
holds them) as it sits in memory and as its checkpoint saves it: every array of the state the
trainer's own `strip_frames` keeps (the frames left out, rendered again on resume). The file adds
msgpack's few bytes per array and the run's JSON meta to that.

  python benchmarks/buffer_memory.py --out results/benchmarks/buffer_memory.json
"""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ddpgwb_jax import _xla, provenance  # noqa: E402

_xla.configure()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from ddpgwb_jax.config import resolve  # noqa: E402
from ddpgwb_jax.names import TASK_NAMES  # noqa: E402
from ddpgwb_jax.training import make_train, seed_keys  # noqa: E402

CARD_BYTES = 80e9
# the paper's image run, as experiments/images.py trains it
PAPER_IMAGE = ("obs=image", "total_steps=400000", "update_ratio=0.5", "agent.buffer_size=100000")


def bytes_of(tree) -> int:
    return int(sum(np.prod(x.shape) * x.dtype.itemsize for x in jax.tree.leaves(tree)))


def checkpoint_row(task: str, image_size: int, seeds: int) -> dict:
    """Bytes of the paper's `seeds`-seed image run in memory and in its checkpoint."""
    cfg = resolve([f"task={task}", *PAPER_IMAGE, f"image_size={image_size}", f"seeds={seeds}"])
    trainer = make_train(cfg)
    ts = jax.eval_shape(jax.vmap(trainer.init), seed_keys(cfg))
    saved = jax.eval_shape(jax.vmap(trainer.strip_frames), ts)
    return {"task": task, "seeds": seeds, "buffer_per_seed": cfg.buffer_capacity,
            "state_bytes": bytes_of(ts), "checkpoint_bytes": bytes_of(saved),
            "largest_saved": largest(saved, 4)}


def largest(tree, n: int) -> list[list]:
    """The n largest arrays of a tree: [path, bytes]."""
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    sized = [[jax.tree_util.keystr(k), bytes_of(x)] for k, x in leaves]
    return sorted(sized, key=lambda r: -r[1])[:n]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--image-size", type=int, default=128)
    p.add_argument("--seeds", type=int, default=5, help="seeds of the checkpoint rows' run")
    p.add_argument("--out", default="")
    args = p.parse_args()
    rows = []
    print("| task | obs | bytes / transition | of which frames | largest buffer on 80 GB |")
    print("|---|---|---|---|---|")
    for task in TASK_NAMES:
        for obs in ("state", "image"):
            cfg = resolve([f"task={task}", f"obs={obs}", f"image_size={args.image_size}",
                           "total_steps=400000", "agent.buffer_size=100000"])  # paper's image run
            ts = jax.eval_shape(make_train(cfg).init, jax.random.key(0))
            replay = ts.replay.replay if obs == "image" else ts.replay
            capacity = replay.data.obs.shape[0]
            # the image buffer's ring of truncations' last frames counts too
            last = bytes_of(ts.replay.last) if obs == "image" else 0
            per = (bytes_of(replay.data) + last) / capacity
            frames = (bytes_of(replay.data.frames) + last) / capacity if obs == "image" else 0
            rows.append({"task": task, "obs": obs, "bytes_per_transition": per,
                         "frame_bytes": frames, "largest_buffer_80gb": int(CARD_BYTES // per)})
            print(f"| {task} | {obs} | {per:,.0f} | {frames:,.0f} | {int(CARD_BYTES // per):,} |")
    checkpoints = []
    print(f"\nThe paper's image run, {args.seeds} seeds: in memory and in its checkpoint")
    print("| task | state in memory (GB) | checkpoint (GB) |")
    print("|---|---|---|")
    for task in TASK_NAMES:
        row = checkpoint_row(task, args.image_size, args.seeds)
        checkpoints.append(row)
        print(f"| {task} | {row['state_bytes'] / 1e9:.2f} | {row['checkpoint_bytes'] / 1e9:.3f} |")
    if args.out:
        doc = {**provenance.stamp(), "image_size": args.image_size, "views": 2, "rows": rows,
               "checkpoint_rows": checkpoints}
        Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
