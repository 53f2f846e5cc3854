"""Rendered env-steps/s: env step + both 128 x 128 views per env, against the state env alone.

Random actions, compile excluded, best of two timed runs; the same card runs both columns.

  python benchmarks/render_throughput.py --num-envs 64,256,1024 \
      --out results/benchmarks/render_throughput.json
"""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

from env_throughput import mjx_steps_per_s  # noqa: E402

from ddpgwb_jax import provenance  # noqa: E402
from ddpgwb_jax.envs import make_env  # noqa: E402
from ddpgwb_jax.render import make_renderer  # noqa: E402


def steps_per_s(task: str, num_envs: int, horizon: int, size: int, render: bool) -> float:
    draw = make_renderer(make_env(task).mj_model, height=size, width=size).render
    return mjx_steps_per_s(task, num_envs, horizon, observe=draw if render else None)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="stacking")
    p.add_argument("--num-envs", default="64,256,1024")
    p.add_argument("--horizon", type=int, default=50)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--out", default="")
    args = p.parse_args()
    rows = []
    print("| task | num_envs | state env-steps/s | rendered env-steps/s | ratio |")
    print("|---|---|---|---|---|")
    for task in args.tasks.split(","):
        for n in map(int, args.num_envs.split(",")):
            state = steps_per_s(task, n, args.horizon, args.size, render=False)
            rendered = steps_per_s(task, n, args.horizon, args.size, render=True)
            rows.append({"task": task, "num_envs": n, "state_steps_per_s": round(state, 1),
                         "rendered_steps_per_s": round(rendered, 1),
                         "ratio": round(rendered / state, 4)})
            print(f"| {task} | {n} | {state:,.0f} | {rendered:,.0f} | {rendered / state:.1%} |",
                  flush=True)
    if args.out:
        doc = {**provenance.stamp(), "views": 2, "size": args.size, "rows": rows}
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
