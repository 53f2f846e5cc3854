"""How a base controller copes when some of its steps are replaced by other actions.

  python experiments/base_robustness.py --task stacking --episodes 128

With probability p per step the executed action is not the controller's but (a) uniform in
(-1, 1)^5, or (b) the controller's with the gripper commanded fully open. This is what Mixed
Q-control does to the base controller whenever the critic prefers an untrained actor's action,
so it bounds how much an early, poor critic can cost the training episodes. Writes
results/base_robustness_<task>.json and prints a table: success rate and mean steps of the
successful episodes, for the step limit of the task (100) and a longer one.
"""

import argparse
import datetime
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from ddpgwb_jax.controllers import make_controller  # noqa: E402
from ddpgwb_jax.envs import make_env  # noqa: E402
from ddpgwb_jax.envs.core import EnvConfig  # noqa: E402


def make_rollout(task: str, episode_length: int):
    """(key, p, open_only) -> (success, steps) of one episode with perturbed steps."""
    env = make_env(task, EnvConfig(episode_length=episode_length))
    policy = make_controller(task)

    def episode(key, p, open_only):
        key_reset, key = jax.random.split(key)
        state = env.reset(key_reset)

        def body(carry, k):
            state, done, success, steps = carry
            k_mix, k_action = jax.random.split(k)
            action = policy(state.obs)
            other = jnp.where(open_only, action.at[4].set(1.0),
                              jax.random.uniform(k_action, (5,), minval=-1.0, maxval=1.0))
            action = jnp.where(jax.random.uniform(k_mix) < p, other, action)
            nxt = env.step(state, action)
            success = success | (nxt.success & ~done)
            steps = steps + (~done).astype(jnp.int32)
            done = done | nxt.terminated | nxt.truncated
            state = jax.tree.map(lambda old, new: jnp.where(done, old, new), state, nxt)
            return (state, done, success, steps), None

        init = (state, jnp.bool_(False), jnp.bool_(False), jnp.int32(0))
        (_, _, success, steps), _ = jax.lax.scan(body, init, jax.random.split(key, episode_length))
        return success, steps

    return jax.jit(jax.vmap(episode, in_axes=(0, None, None)))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="stacking")
    p.add_argument("--episodes", type=int, default=128)
    p.add_argument("--probs", default="0,0.02,0.05,0.1,0.2")
    p.add_argument("--lengths", default="100,200", help="step limits to try")
    p.add_argument("--out", default="")
    args = p.parse_args()
    probs = [float(x) for x in args.probs.split(",")]
    keys = jax.random.split(jax.random.key(0), args.episodes)
    rows = []
    print("| perturbation | p | step limit | success | mean steps (successes) |")
    print("|---|---|---|---|---|")
    for length in (int(x) for x in args.lengths.split(",")):
        rollout = make_rollout(args.task, length)
        for open_only in (False, True):
            for prob in probs:
                success, steps = jax.device_get(rollout(keys, prob, open_only))
                kind = "gripper opened" if open_only else "uniform random action"
                mean_steps = float(steps[success].mean()) if success.any() else 0.0
                rows.append({"perturbation": kind, "p": prob, "episode_length": length,
                             "success_rate": float(success.mean()), "mean_steps": mean_steps})
                print(f"| {kind} | {prob} | {length} | {100 * success.mean():.1f}% | "
                      f"{mean_steps:.1f} |", flush=True)
    dev = jax.devices()[0]
    doc = {"card": getattr(dev, "device_kind", dev.platform), "date": datetime.date.today().isoformat(),
           "command": "python experiments/base_robustness.py " + " ".join(sys.argv[1:]),
           "task": args.task, "episodes": args.episodes, "rows": rows}
    out = Path(args.out) if args.out else ROOT / "results" / f"base_robustness_{args.task}.json"
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
