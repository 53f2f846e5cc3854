"""Replay-buffer bytes per transition, state and image policies, from the trainer's own state.

Shapes come from `jax.eval_shape` of the trainer's init (nothing is allocated or compiled), so
the figures are exactly what a run holds (for images: the frame slots, the ring of truncated
episodes' last frames and the state transition), for the paper's image run (a buffer of 1e5 per
seed, 100-step episodes). "Largest buffer" is how many transitions of one seed fit in 80 GB
(10^9 bytes) of card memory, ignoring the networks and the envs (small beside it).

  python benchmarks/buffer_memory.py --out results/benchmarks/buffer_memory.json
"""

import argparse
import datetime
import json
import shlex
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from ddpgwb_jax.config import resolve  # noqa: E402
from ddpgwb_jax.names import TASK_NAMES  # noqa: E402
from ddpgwb_jax.training import make_train  # noqa: E402

CARD_BYTES = 80e9


def bytes_of(tree) -> int:
    return int(sum(np.prod(x.shape) * x.dtype.itemsize for x in jax.tree.leaves(tree)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--image-size", type=int, default=128)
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
    if args.out:
        doc = {"date": datetime.date.today().isoformat(),
               "command": "python benchmarks/buffer_memory.py " + shlex.join(sys.argv[1:]),
               "image_size": args.image_size, "views": 2, "rows": rows}
        Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
