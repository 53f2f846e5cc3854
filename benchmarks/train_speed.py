"""Gradient updates/s of the DDPGwB update, and the split of a training period's time.

  python benchmarks/train_speed.py --seeds 1,8,32,64            # updates/s, seeds vmapped
  python benchmarks/train_speed.py --seeds 64 --unroll 1,4       # the update scan unrolled
  python benchmarks/train_speed.py --seeds 64 --precision default,float32    # matmul precision
  python benchmarks/train_speed.py --seeds 64 --net-dtype float32,bfloat16    # bf16 hidden layers
  python benchmarks/train_speed.py --seeds 64 --set agent.flat_opt=true       # one Adam vector
  python benchmarks/train_speed.py --split --task stacking --seeds 5
  python benchmarks/train_speed.py --seeds 5 --updates 100 --image-dtype float32,bfloat16
  python benchmarks/train_speed.py --split --seeds 5 --set obs=image update_ratio=0.5 \
      agent.buffer_size=100000 total_steps=400000            # an image run's period

Updates: each seed owns a replay buffer of random transitions; one compiled program runs
`--updates` steps of (sample a batch of 256, base actions at s and s', critic step, actor step,
Polyak) in `lax.scan`, vmapped over seeds. Split: one evaluation period of the default (fast)
preset, timed as its three parts: collecting (env steps + Mixed Q-control), updating, and the
100-episode evaluation (`--set` adds training overrides, e.g. an image run's), and the whole
run's time those parts add up to. Compile time is excluded from every rate and reported on its own.
Writes results/benchmarks/train_speed.json (merged per card) and prints markdown tables.
"""

import argparse
import dataclasses
import datetime
import json
import sys
import time
from pathlib import Path
from typing import Callable

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from ddpgwb_jax.buffer import make_buffer  # noqa: E402
from ddpgwb_jax.config import COMPUTE_DTYPES, resolve  # noqa: E402
from ddpgwb_jax.controllers import make_controller  # noqa: E402
from ddpgwb_jax.distributed import card  # noqa: E402
from ddpgwb_jax.envs import make_env  # noqa: E402
from ddpgwb_jax.training import agent_for, make_train, seed_keys  # noqa: E402
from ddpgwb_jax.types import Transition  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def timed(fn, *args, repeats: int = 2):
    """(best seconds over `repeats` runs after a compile run, compile seconds)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best, compile_s


# float32 matmul precisions that lower to different programs ("default" is XLA's DEFAULT, which
# on recent NVIDIA cards computes float32 matmuls as TF32; jax's "bfloat16" is that same DEFAULT)
PRECISIONS = ("default", "tensorfloat32", "float32")


def update_rate(num_seeds: int, num_updates: int, capacity: int = 100_000, unroll: int = 1,
                precision: str = "default", net_dtype: str = "float32",
                overrides: tuple = ()) -> dict:
    """Updates/s over `num_seeds` vmapped seeds.

    `precision` is the float32 matmul precision the programs are traced with
    (`jax.default_matmul_precision`; "default": the backend's, TF32 on recent NVIDIA cards);
    `net_dtype` the compute dtype of the networks' hidden layers (`agent.net_dtype`);
    `overrides` further training overrides that shape the agent (e.g. agent.flat_opt=true).
    """
    cfg = resolve([f"agent.net_dtype={net_dtype}", *overrides])
    env = make_env("stacking")  # the agent of a default stacking run (its inputs included)
    agent = agent_for(cfg, env, [make_controller("stacking")])
    buffer = make_buffer(capacity, cfg.agent.batch_size)

    def setup(key):
        k_agent, k_data = jax.random.split(key)
        leaves = jax.random.uniform(k_data, (capacity, 20 + 5 + 20))
        data = Transition(obs=leaves[:, :20], action=leaves[:, 20:25] * 2 - 1,
                          reward=(leaves[:, 0] > 0.9).astype(jnp.float32),
                          terminated=leaves[:, 1] > 0.9, truncated=leaves[:, 2] > 0.99,
                          next_obs=leaves[:, 25:])
        replay = buffer.add(buffer.init(jax.tree.map(lambda x: x[0], data)), data)
        return agent.init(k_agent), replay, key

    def run(agent_state, replay, key):
        def body(carry, _):
            agent_state, key = carry
            key, k = jax.random.split(key)
            agent_state, metrics = agent.update(agent_state, buffer.sample(replay, k))
            return (agent_state, key), metrics["critic_loss"]

        (agent_state, _), losses = jax.lax.scan(body, (agent_state, key), None, length=num_updates,
                                                unroll=unroll)
        return agent_state, losses[-1]

    state = jax.jit(jax.vmap(setup))(seed_keys(dataclasses.replace(resolve([]), seeds=num_seeds)))
    with jax.default_matmul_precision(None if precision == "default" else precision):
        seconds, compile_s = timed(jax.jit(jax.vmap(run)), *state)
    return {"seeds": num_seeds, "updates_per_seed": num_updates, "unroll": unroll,
            "precision": precision, "net_dtype": net_dtype, "overrides": list(overrides),
            "seconds": round(seconds, 3),
            "compile_s": round(compile_s, 1),
            "updates_per_s": round(num_seeds * num_updates / seconds)}


def random_image_batch(key: jax.Array, n: int, shape: tuple[int, ...]) -> Transition:
    """`n` random stacking transitions with random uint8 frames of `shape` at s and s'."""
    k_data, k_frames = jax.random.split(key)
    leaves = jax.random.uniform(k_data, (n, 20 + 5 + 20))
    frames = jax.random.randint(k_frames, (2, n, *shape), 0, 256).astype(jnp.uint8)
    return Transition(obs=leaves[:, :20], action=leaves[:, 20:25] * 2 - 1,
                      reward=(leaves[:, 0] > 0.9).astype(jnp.float32),
                      terminated=leaves[:, 1] > 0.9, truncated=leaves[:, 2] > 0.99,
                      next_obs=leaves[:, 25:], frames=frames[0], next_frames=frames[1])


def image_update_rate(num_seeds: int, num_updates: int, dtype: str = "float32",
                      size: int = 128, overrides: tuple = ()) -> dict:
    """Updates/s of the image agent's update (CNN actor, state critic) over vmapped seeds.

    Each seed updates on its own fixed batch of 256 random transitions with random uint8 frames
    (two views of `size` x `size`): the networks' work of a training update, without the
    buffer's gather of the frames. `overrides`: as for `update_rate`.
    """
    cfg = resolve(["obs=image", f"image_size={size}", f"agent.image_dtype={dtype}", *overrides])
    env = make_env("stacking")
    shape = (2, size, size, 3)
    agent = agent_for(cfg, env, [make_controller("stacking")], image_shape=shape)
    n = cfg.agent.batch_size

    def setup(key):
        k_agent, k_data = jax.random.split(key)
        return agent.init(k_agent), random_image_batch(k_data, n, shape)

    def run(agent_state, batch):
        def body(agent_state, _):
            agent_state, metrics = agent.update(agent_state, batch)
            return agent_state, metrics["critic_loss"]

        agent_state, losses = jax.lax.scan(body, agent_state, None, length=num_updates)
        return agent_state, losses[-1]

    state = jax.jit(jax.vmap(setup))(seed_keys(dataclasses.replace(cfg, seeds=num_seeds)))
    seconds, compile_s = timed(jax.jit(jax.vmap(run)), *state)
    return {"obs": "image", "image_size": size, "image_dtype": dtype, "seeds": num_seeds,
            "overrides": list(overrides), "updates_per_seed": num_updates,
            "seconds": round(seconds, 3),
            "compile_s": round(compile_s, 1),
            "updates_per_s": round(num_seeds * num_updates / seconds)}


def _part(name: str, seconds: float, compile_s: float) -> None:
    # each part as it is timed, so a run stopped part-way still tells something
    print(f"  {name}: {seconds:.3f} s per period (compile {compile_s:.1f} s)", file=sys.stderr,
          flush=True)


def period_split(task: str, num_seeds: int, overrides: tuple[str, ...] = ()) -> dict:
    cfg = resolve([f"task={task}", f"seeds={num_seeds}", *overrides, "eval_overlap=off"])
    env_only = dataclasses.replace(cfg, update_ratio=1e-9)  # 1 update per iteration
    out = {"task": task, "seeds": num_seeds, "overrides": list(overrides),
           "num_envs": cfg.num_envs, "evaluations": cfg.num_evals,
           "steps_per_period": cfg.steps_per_eval, "updates_per_period": cfg.iters_per_eval *
           cfg.updates_per_iter, "eval_episodes": cfg.eval_episodes}
    for name, c in (("collect_and_update", cfg), ("collect_only", env_only)):
        trainer = make_train(c)
        state = jax.jit(jax.vmap(trainer.init))(seed_keys(c))
        seconds, compile_s = timed(jax.jit(jax.vmap(trainer.learn)), state)
        out[f"{name}_s"], out[f"{name}_compile_s"] = round(seconds, 3), round(compile_s, 1)
        _part(name, seconds, compile_s)
        if name == "collect_and_update":
            params = state.agent.actor_params
            keys = jax.vmap(trainer.eval_key)(state)
            seconds, compile_s = timed(jax.jit(jax.vmap(trainer.score)), params, keys)
            out["eval_s"], out["eval_compile_s"] = round(seconds, 3), round(compile_s, 1)
            _part("eval", seconds, compile_s)
    # the default on a GPU: the period's collecting also steps the last period's test episodes
    # (image runs always evaluate on their own)
    trainer = make_train(dataclasses.replace(cfg, eval_overlap="on"))
    out["separate_period_s"] = round(out["collect_and_update_s"] + out["eval_s"], 3)
    period = out["separate_period_s"]
    if trainer.learn_overlapped is not None:
        state = jax.jit(jax.vmap(trainer.init))(seed_keys(cfg))
        seconds, compile_s = timed(jax.jit(jax.vmap(trainer.learn_overlapped)), state)
        out["overlapped_period_s"] = round(seconds, 3)
        out["overlapped_compile_s"] = round(compile_s, 1)
        _part("overlapped_period", seconds, compile_s)
        period = seconds
    # every period alike, without the final test and compiling
    out["run_s_from_periods"] = round(cfg.num_evals * period, 1)
    out["update_s"] = round(out["collect_and_update_s"] - out["collect_only_s"], 3)
    out["env_steps_per_s"] = round(num_seeds * cfg.steps_per_eval / out["collect_only_s"])
    out["updates_per_s"] = round(num_seeds * out["updates_per_period"] / max(out["update_s"], 1e-9))
    return out


def _merge(entry: dict, field: str, rows: list, key: Callable[[dict], tuple]) -> None:
    """entry[field] += rows, each replacing the card's earlier row of the same key."""
    new = {key(r) for r in rows}
    entry[field] = [r for r in entry.get(field, []) if key(r) not in new] + rows


def _split_key(row: dict) -> tuple:
    return row["task"], row["seeds"], tuple(row.get("overrides", ()))


def _image_key(row: dict) -> tuple:
    return row["seeds"], row["image_size"], row["image_dtype"], tuple(row.get("overrides", ()))


def _update_key(row: dict) -> tuple:
    return (row["seeds"], row["unroll"], row["precision"], row.get("net_dtype", "float32"),
            tuple(row.get("overrides", ())))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1,8,32,64")
    parser.add_argument("--updates", type=int, default=2000)
    parser.add_argument("--unroll", default="1",
                        help="comma-separated unroll factors of the update scan to compare")
    parser.add_argument("--precision", default="default",
                        help="comma-separated float32 matmul precisions to compare: "
                             + ", ".join(PRECISIONS))
    parser.add_argument("--net-dtype", default="float32",
                        help="comma-separated compute dtypes of the networks' hidden layers to "
                             "compare: " + ", ".join(COMPUTE_DTYPES))
    parser.add_argument("--split", action="store_true", help="time one period's parts instead")
    parser.add_argument("--image-dtype", default="",
                        help="time the image agent's update instead, with these comma-separated "
                             "CNN compute dtypes (float32, bfloat16)")
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--task", default="stacking")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                        help="training overrides of the timed run (--split, e.g. obs=image) "
                             "or of the timed agent (e.g. agent.flat_opt=true)")
    parser.add_argument("--out", default=str(ROOT / "results" / "benchmarks" / "train_speed.json"))
    args = parser.parse_args()
    for p in args.precision.split(","):
        if p not in PRECISIONS:
            parser.error(f"unknown precision {p!r}; valid: {', '.join(PRECISIONS)} (jax's "
                         "'bfloat16' lowers float32 matmuls exactly as 'default' does)")
    for what, given in (("image dtype", args.image_dtype), ("net dtype", args.net_dtype)):
        for d in filter(None, given.split(",")):
            if d not in COMPUTE_DTYPES:
                parser.error(f"unknown {what} {d!r}; valid: {', '.join(COMPUTE_DTYPES)}")
    try:  # a bad task or override fails here, before any compiling
        resolve([f"task={args.task}", *args.set])
    except ValueError as err:
        parser.error(str(err))
    seeds = [int(s) for s in args.seeds.split(",")]
    path = Path(args.out)
    doc = json.loads(path.read_text()) if path.exists() else {}
    entry = doc.setdefault(card(), {})
    # the card's latest command; rows merged with earlier ones carry their own command too
    stamp = {"date": datetime.date.today().isoformat(),
             "command": "python benchmarks/train_speed.py " + " ".join(sys.argv[1:])}
    entry.update(stamp)
    if args.split:
        rows = [{**period_split(args.task, s, tuple(args.set)), **stamp} for s in seeds]
        _merge(entry, "period_split", rows, _split_key)
        print("| task | overrides | seeds | envs/seed | collect s | update s | eval s | period, "
              "separate eval s | period, overlapped eval s | env-steps/s | updates/s | "
              "periods | run s from periods |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['task']} | {' '.join(r['overrides']) or '-'} | {r['seeds']} | "
                  f"{r['num_envs']} | {r['collect_only_s']} | {r['update_s']} | {r['eval_s']} | "
                  f"{r['separate_period_s']} | {r.get('overlapped_period_s', '-')} | "
                  f"{r['env_steps_per_s']:,} | {r['updates_per_s']:,} | {r['evaluations']} | "
                  f"{r['run_s_from_periods']:,} |", flush=True)
    elif args.image_dtype:
        print("| seeds | image | CNN dtype | overrides | updates/seed | s | "
              "updates/s (all seeds) |")
        print("|---|---|---|---|---|---|---|")
        rows = []
        for s in seeds:
            for d in args.image_dtype.split(","):
                r = {**image_update_rate(s, args.updates, d, args.image_size,
                                         tuple(args.set)), **stamp}
                rows.append(r)
                print(f"| {s} | 2 x {r['image_size']}^2 | {d} | "
                      f"{' '.join(r['overrides']) or '-'} | {r['updates_per_seed']} | "
                      f"{r['seconds']} | {r['updates_per_s']:,} |", flush=True)
        _merge(entry, "image_updates", rows, _image_key)
    else:
        print("| seeds | unroll | precision | net dtype | overrides | updates/seed | s | "
              "updates/s (all seeds) |")
        print("|---|---|---|---|---|---|---|---|")
        rows = []
        for s in seeds:
            for u in (int(x) for x in args.unroll.split(",")):
                for p in args.precision.split(","):
                    for d in args.net_dtype.split(","):
                        r = {**update_rate(s, args.updates, unroll=u, precision=p,
                                           net_dtype=d, overrides=tuple(args.set)), **stamp}
                        rows.append(r)
                        print(f"| {s} | {u} | {p} | {d} | {' '.join(r['overrides']) or '-'} | "
                              f"{r['updates_per_seed']} | "
                              f"{r['seconds']} | {r['updates_per_s']:,} |", flush=True)
        _merge(entry, "updates", rows, _update_key)
    path.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
