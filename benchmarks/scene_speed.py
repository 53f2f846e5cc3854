r"""MJX env-steps/s of the task scenes at several git revisions, on this machine.

Compares scene versions (e.g. before and after the cup scenes' contact pairs were pruned) with
the code of each revision: every revision is checked out into a temporary git worktree and
timed by its own rollout CLI (`python -m ddpgwb_jax.rollout ... policy=random`, one compiled
run, compile excluded), best of `--repeats` runs.

  python benchmarks/scene_speed.py --revs 1be2085,HEAD --tasks block_cup,cup_cup,stacking \
      --num-envs 16 --out results/benchmarks/scene_speed_cpu.json
"""

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ddpgwb_jax import provenance  # noqa: E402


def rate(tree: Path, task: str, num_envs: int, steps: int) -> float:
    """env-steps/s printed by the tree's rollout CLI."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-m", "ddpgwb_jax.rollout", f"task={task}",
                          f"num_envs={num_envs}", f"steps={steps}", "policy=random"],
                         cwd=tree, env=env, capture_output=True, text=True, check=True).stdout
    return float(re.search(r"([\d,]+) env-steps/s", out).group(1).replace(",", ""))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--revs", default="HEAD", help="comma-separated git revisions")
    p.add_argument("--tasks", default="stacking,block_cup,cup_cup")
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--out", default=str(ROOT / "results" / "benchmarks" / "scene_speed.json"))
    args = p.parse_args()
    rows = []
    print("| revision | task | env-steps/s |\n|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for rev in args.revs.split(","):
            sha = subprocess.run(["git", "rev-parse", "--short", rev], cwd=ROOT,
                                 capture_output=True, text=True, check=True).stdout.strip()
            tree = Path(tmp) / sha
            subprocess.run(["git", "worktree", "add", "--detach", str(tree), sha], cwd=ROOT,
                           capture_output=True, check=True)
            try:
                for task in args.tasks.split(","):
                    best = max(rate(tree, task, args.num_envs, args.steps)
                               for _ in range(args.repeats))
                    rows.append({"revision": sha, "task": task, "num_envs": args.num_envs,
                                 "env_steps_per_s": round(best, 1)})
                    print(f"| {sha} | {task} | {best:,.0f} |", flush=True)
            finally:
                subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT,
                               capture_output=True)
    doc = {**provenance.stamp(), "steps": args.steps, "rows": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
