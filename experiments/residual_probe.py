"""What a Residual RL actor adds to its base controller, read from a run's checkpoint.

  python experiments/residual_probe.py --run runs/stacking-residual-... [--last 3000]

Loads the run's training state (`checkpoint.msgpack`: actor, replay buffer) and, on the states of
the last `--last` transitions stored in the replay buffer (the states the run visited most
recently), compares the executed noise-free action clip(b(s) + scale mu(s)) with the base
controller's b(s). Prints and writes the mean and mean absolute correction per action axis and
the share of states where it exceeds 0.05 and 0.5: a steady correction of r on a position axis
shifts the proportional controller's resting point by atanh(r) / 5 (2 cm for r = 0.1). Needs no
env steps: it reads the states from the buffer.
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
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from ddpgwb_jax import provenance  # noqa: E402
from ddpgwb_jax.config import from_dict  # noqa: E402
from ddpgwb_jax.policies import load_training_state  # noqa: E402
from ddpgwb_jax.runner import CHECKPOINT  # noqa: E402

AXES = ("x", "y", "z", "yaw", "grip")


def corrections(run_dir: Path, last: int, seed_index: int = 0, env=None,
                controllers=None) -> tuple[dict, dict]:
    """(the run's config as a dict, per-axis statistics of act(s) - b(s) on recent states).

    `env` and `controllers` replace the task's, as in `runner.run` (tests use a toy env).
    """
    cfg_dict = json.loads((run_dir / "config.json").read_text())
    if from_dict(cfg_dict).algo != "residual":
        raise ValueError(f"{run_dir} is a run of algo={cfg_dict['algo']}, not residual")
    _, env, controllers, trainer, state, meta = load_training_state(run_dir, env, controllers)
    params = jax.tree.map(lambda x: x[seed_index], state.agent.actor_params)
    replay = jax.tree.map(lambda x: x[seed_index], state.replay)
    size, ptr = int(replay.size), int(replay.ptr)
    capacity = replay.data.obs.shape[0]
    n = min(last, size)
    rows = (ptr - n + np.arange(n)) % capacity  # the n most recently written slots
    obs = jnp.asarray(replay.data.obs)[rows]
    base = jax.vmap(controllers[0])(obs)  # Residual RL corrects the first controller
    executed = jax.vmap(lambda o: trainer.agent.act(params, o))(obs)
    delta = np.asarray(executed - base)
    axes = AXES if delta.shape[1] == len(AXES) else [str(i) for i in range(delta.shape[1])]
    stats = {"states": n, "evals_done": meta["evals"],
             "env_steps": int(state.env_steps[seed_index]),
             "axes": {a: {"mean": round(float(delta[:, i].mean()), 4),
                          "mean_abs": round(float(np.abs(delta[:, i]).mean()), 4),
                          "share_above_0.05": round(float((np.abs(delta[:, i]) > 0.05).mean()), 4),
                          "share_above_0.5": round(float((np.abs(delta[:, i]) > 0.5).mean()), 4)}
                      for i, a in enumerate(axes)}}
    return cfg_dict, stats


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", required=True, help="a Residual RL run directory with a checkpoint")
    p.add_argument("--last", type=int, default=3000, help="recent buffer states to read")
    p.add_argument("--out", default="")
    args = p.parse_args()
    run_dir = Path(args.run)
    if not (run_dir / CHECKPOINT).is_file():
        p.error(f"{run_dir} holds no {CHECKPOINT}: not a training run directory")
    try:
        cfg, stats = corrections(run_dir, args.last)
    except ValueError as e:
        p.error(str(e))
    print(f"{stats['states']} states, after {stats['evals_done']} evaluations "
          f"({stats['env_steps']:,} env steps)")
    print("| axis | mean correction | mean abs | share > 0.05 | share > 0.5 |")
    print("|---|---|---|---|---|")
    for a, s in stats["axes"].items():
        print(f"| {a} | {s['mean']:+.4f} | {s['mean_abs']:.4f} | "
              f"{100 * s['share_above_0.05']:.1f}% | {100 * s['share_above_0.5']:.1f}% |")
    doc = {**provenance.stamp(), "config": cfg, **stats}
    out = Path(args.out) if args.out else ROOT / "results" / "probes" / "residual_probe.json"
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
