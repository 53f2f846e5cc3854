"""The README's pictures: both camera views of each task, and episode clips of its policies.

  python experiments/media.py                                  # views + base-controller clips
  python experiments/media.py --policy results/runs/ddpgwb_stacking  # also a trained run's clip

Writes docs/views_<task>.png (left | right view of a fresh episode, as the image policy sees it)
and docs/<task>_<policy>.gif (one episode, views side by side).
"""

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from ddpgwb_jax.envs import make_env  # noqa: E402
from ddpgwb_jax.evaluate import EvaluateConfig, write_video  # noqa: E402
from ddpgwb_jax.names import TASK_NAMES  # noqa: E402
from ddpgwb_jax.render import make_renderer  # noqa: E402

DOCS = ROOT / "docs"


def views(task: str, seed: int = 0) -> Path:
    import imageio.v3 as iio

    env = make_env(task)
    frames = jax.jit(make_renderer(env.mj_model).render)(env.reset(jax.random.key(seed)).data)
    path = DOCS / f"views_{task}.png"
    iio.imwrite(path, np.concatenate(list(np.asarray(frames)), axis=1))
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default=",".join(TASK_NAMES))
    p.add_argument("--policy", action="append", default=[],
                   help="a finished run directory (repeatable); its task's clip is added")
    p.add_argument("--no-base", action="store_true", help="skip the base-controller clips")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    DOCS.mkdir(exist_ok=True)
    for task in args.tasks.split(","):
        print("wrote", views(task))
        if not args.no_base:
            write_video(EvaluateConfig(task=task, policy="default", seed=args.seed,
                                       video=str(DOCS / f"{task}_base.gif"), video_episodes=1))
    for run in args.policy:
        task = json.loads((Path(run) / "config.json").read_text())["task"]
        write_video(EvaluateConfig(task=task, policy=run, seed=args.seed,
                                   video=str(DOCS / f"{task}_{Path(run).name}.gif"),
                                   video_episodes=1))


if __name__ == "__main__":
    main()
