"""Does a DDPGwB critic tell the episodes that will succeed from those that will fail?

  python experiments/q_probe.py --run runs/cup_cup-ddpgwb-... --episodes 200 \
      --out results/probes/q_probe/<name>.json

Loads a finished (or stopped) run's checkpoint: the best actor, which is what the run tests, and
the latest critic. Runs the best actor of every seed noise-free for `--episodes` episodes of the
run's task and, at every step, reads the critic's Q(s, mu(s)) and Q(s, b(s)) (b: the first base
controller). Each episode is classed by its end: success, failure (a cup tipped or an object left
the table) or time-out. Written per seed and outcome: the episodes, the mean Q at the first step,
over the episode and 10 steps before its end; and, at steps 0, 20 and 40, the AUC with which
Q(s, mu(s)) ranks the episodes that go on to succeed above those that do not (0.5: no better than
chance). A critic that cannot see a failure coming cannot steer the actor away from it.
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

from ddpgwb_jax import provenance  # noqa: E402
from ddpgwb_jax.config import from_dict  # noqa: E402
from ddpgwb_jax.episode import run_episode  # noqa: E402
from ddpgwb_jax.policies import load_training_state  # noqa: E402
from ddpgwb_jax.runner import CHECKPOINT  # noqa: E402

AUC_STEPS = (0, 20, 40)
OUTCOMES = ("success", "failure", "time_out")
BEFORE_END = 10


def auc(pos: np.ndarray, neg: np.ndarray) -> float | None:
    """P(a random positive scores above a random negative), ties counted half."""
    if len(pos) == 0 or len(neg) == 0:
        return None
    diff = pos[:, None] - neg[None, :]
    return float(np.mean((diff > 0) + 0.5 * (diff == 0)))


def summarise(q_mu: np.ndarray, q_base: np.ndarray, outcome: np.ndarray,
              end: np.ndarray) -> dict:
    """Statistics of one seed: q_* [E, T] per step, outcome [E] str, end [E] last step index."""
    out = {"episodes": {k: int(np.sum(outcome == k)) for k in OUTCOMES}}
    live = np.arange(q_mu.shape[1])[None, :] <= end[:, None]

    def episode_mean(q):  # [E]: each episode's mean over its own steps
        return np.sum(np.where(live, q, 0.0), 1) / np.sum(live, 1)

    per_episode = {"q_mu_first": q_mu[:, 0], "q_mu_mean": episode_mean(q_mu),
                   f"q_mu_{BEFORE_END}_before_end":
                       q_mu[np.arange(len(end)), np.maximum(end - BEFORE_END, 0)],
                   "q_base_mean": episode_mean(q_base)}
    for kind in OUTCOMES:
        sel = outcome == kind
        if sel.any():
            out[kind] = {k: round(float(v[sel].mean()), 4) for k, v in per_episode.items()}
    won = outcome == "success"
    out["auc_success_vs_rest"] = {}
    for t in AUC_STEPS:
        alive = end >= t  # episodes still running at step t
        a = auc(q_mu[alive & won, t], q_mu[alive & ~won, t])
        out["auc_success_vs_rest"][str(t)] = None if a is None else round(a, 4)
    return out


def probe(run_dir: Path, episodes: int, seed: int = 12345, env=None, controllers=None) -> dict:
    """The document `main` writes.

    `env` and `controllers` replace the task's, as in `runner.run` (tests use a toy env).
    """
    cfg = from_dict(json.loads((run_dir / "config.json").read_text()))
    if cfg.algo != "ddpgwb":  # the others' critics are not Q(obs, action) or not exposed
        raise ValueError(f"{run_dir} is a run of algo={cfg.algo}, whose critic this probe "
                         "cannot read (it needs an observation critic: ddpgwb)")
    cfg, env, controllers, trainer, state, meta = load_training_state(run_dir, env, controllers)
    horizon, base = cfg.episode_length, controllers[0]

    def episode(actor, critic, key):
        def emit(step):
            obs = step.state.obs
            return {"q_mu": trainer.agent.q(critic, obs, step.action),
                    "q_base": trainer.agent.q(critic, obs, base(obs)),
                    "success": step.next.success,
                    "failure": step.next.failure | step.next.off_table,
                    "done": step.next.terminated | step.next.truncated}

        policy = lambda obs: trainer.agent.act(actor, obs)  # noqa: E731
        return run_episode(env, policy, key, horizon, emit=emit)[2]

    run = jax.jit(jax.vmap(episode, in_axes=(None, None, 0)))
    seeds = {}
    for i in range(cfg.seeds):
        actor = jax.tree.map(lambda x, i=i: x[i], state.best_actor_params)
        critic = jax.tree.map(lambda x, i=i: x[i], state.agent.critic_params)
        keys = jax.random.split(jax.random.key(seed + i), episodes)
        tr = jax.device_get(run(actor, critic, keys))
        done = tr["done"]
        end = np.where(done.any(1), done.argmax(1), horizon - 1)
        rows = np.arange(episodes)
        outcome = np.where(tr["success"][rows, end], "success",
                           np.where(tr["failure"][rows, end], "failure", "time_out"))
        seeds[str(cfg.seed + i)] = summarise(tr["q_mu"], tr["q_base"], outcome, end)
    return {**provenance.stamp(), "run": str(run_dir), "task": cfg.task, "algo": cfg.algo,
            "evals_done": meta.get("evals"), "episodes_per_seed": episodes, "seeds": seeds}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", required=True, help="a DDPGwB run directory with a checkpoint")
    p.add_argument("--episodes", type=int, default=200, help="test episodes per seed")
    p.add_argument("--out", default="")
    args = p.parse_args(argv)
    run_dir = Path(args.run)
    if not (run_dir / CHECKPOINT).is_file():
        p.error(f"{run_dir} holds no {CHECKPOINT} (a finished cell's copy keeps none)")
    if args.episodes < 2:
        p.error(f"--episodes must be at least 2, got {args.episodes}")
    try:
        doc = probe(run_dir, args.episodes)
    except ValueError as e:
        p.error(str(e))
    for s, row in doc["seeds"].items():
        print(f"seed {s}: {row['episodes']}  AUC(success vs rest) at steps "
              f"{row['auc_success_vs_rest']}")
        for kind in OUTCOMES:
            if kind in row:
                print(f"  {kind}: {row[kind]}")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
