"""The host side of a training run: compile, loop over evaluation periods, write files.

Each evaluation period is one call of a compiled, seed-vmapped program; between calls the host
only copies the period's small record back, writes metrics rows, shows progress and, every
`checkpoint_every` periods, writes the whole state. Nothing here runs inside jit.
"""

import datetime
import json
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ddpgwb_jax import checkpoint, distributed
from ddpgwb_jax.config import TrainConfig, to_dict
from ddpgwb_jax.names import CUSTOM_PARTS_FILE, POLICY_FILE
from ddpgwb_jax.training import PeriodRecord, Trainer, make_train, seed_keys

CHECKPOINT = "checkpoint.msgpack"


def _write_json(path: Path, doc: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    os.replace(tmp, path)


def _rows(cfg: TrainConfig, rec: PeriodRecord, evals_done: int, wall: float) -> list[dict]:
    host = distributed.to_host(rec._asdict())
    rows = []
    for i in range(cfg.seeds):
        row = {"eval": evals_done, "seed": cfg.seed + i, "wall_s": round(wall, 2)}
        for k, v in host.items():
            v = np.asarray(v)[i]
            row[k] = int(v) if np.issubdtype(v.dtype, np.integer) else round(float(v), 6)
        rows.append(row)
    return rows


def _truncate_metrics(path: Path, evals_done: int) -> None:
    """Drops rows written after the checkpoint (a run stopped between the two)."""
    if not path.exists():
        return
    keep = [ln for ln in path.read_text().splitlines()
            if ln and json.loads(ln)["eval"] <= evals_done]
    path.write_text("".join(ln + "\n" for ln in keep))


def seed_sharding(cfg: TrainConfig) -> NamedSharding:
    """Shards the leading seed axis over the local devices (all, or `cfg.devices` of them).

    Seeds never interact, so each device runs its share of seeds with no communication. The
    device count used is the largest that divides the number of seeds. Under jax.distributed
    (several processes) the mesh spans every process's devices, which must divide the seeds.
    """
    if jax.process_count() > 1:
        devices = jax.devices()
        if cfg.seeds % len(devices):
            raise ValueError(f"seeds ({cfg.seeds}) must be a multiple of the {len(devices)} "
                             f"devices of the {jax.process_count()} processes")
        return NamedSharding(Mesh(np.array(devices), ("seed",)), PartitionSpec("seed"))
    available = jax.local_devices()
    wanted = len(available) if cfg.devices == "all" else min(int(cfg.devices), len(available))
    n = max(d for d in range(1, wanted + 1) if cfg.seeds % d == 0)
    return NamedSharding(Mesh(np.array(available[:n]), ("seed",)), PartitionSpec("seed"))


def programs(trainer: Trainer, shard: NamedSharding, keys: jax.Array):
    """The jitted, seed-vmapped programs of a run, and how to lower its two big ones.

    Returns:
      (init_fn, eval_key_fn, abstract, lower): `abstract` is the shape of the training state
      (sharded like the state), and `lower["learn"]()` / `lower["score"]()` lower a period's
      program (its evaluation overlapped where `trainer.overlap`) and a batch of test episodes.
    """
    init_fn = jax.jit(jax.vmap(trainer.init), out_shardings=shard)
    learn_fn = jax.jit(jax.vmap(trainer.learn_overlapped if trainer.overlap else trainer.learn),
                       donate_argnums=0, out_shardings=shard)
    score_fn = jax.jit(jax.vmap(trainer.score), out_shardings=shard)
    eval_key_fn = jax.jit(jax.vmap(trainer.eval_key), out_shardings=shard)
    abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=shard),
                            jax.eval_shape(init_fn, keys))
    lower = {"learn": lambda: learn_fn.lower(abstract),
             "score": lambda: score_fn.lower(abstract.agent.actor_params,
                                             jax.eval_shape(eval_key_fn, abstract))}
    return init_fn, eval_key_fn, abstract, lower


def run(cfg: TrainConfig, run_dir: Path, resume: bool = False, command: str = "",
        env=None, controllers=None) -> dict | None:
    """Runs (or continues) a training run and writes its files.

    Args:
      cfg: the resolved config.
      run_dir: the run directory (created if new).
      resume: continue from `run_dir/checkpoint.msgpack`.
      command: the command line, recorded in the summary.
      env: replaces the task's env (tests use a toy env).
      controllers: replace the task's base controllers.

    Returns:
      The summary dict, or None when the run stopped early, checkpointed, at `cfg.stop_after`
      evaluations or before `cfg.stop_after_s` seconds. With `cfg.checkpoint_every` 0 a run
      that stops early is tested and summarised instead (the summary's `stopped_early`).
    """
    if resume:  # a damaged checkpoint is named before any work, not after the compile
        checkpoint.verify(run_dir / CHECKPOINT)
    main = distributed.is_main()  # only process 0 writes files
    say = _notice(cfg.progress and main)
    say(f"building and compiling {cfg.task} {cfg.algo} x{cfg.seeds} seeds on "
        f"{distributed.card()} (minutes on a CPU the first time; cached after) ...")
    trainer = make_train(cfg, env, controllers)
    shard = seed_sharding(cfg)  # every array below has the seed axis first
    overlap = trainer.overlap  # a period's evaluation runs during the next period
    record_fn = jax.jit(jax.vmap(trainer.record), donate_argnums=0, out_shardings=shard)
    keys = distributed.to_devices(seed_keys(cfg), shard)
    timings = {"compile_s": 0.0, "train_s": 0.0, "test_s": 0.0}

    t0 = time.perf_counter()
    init_fn, eval_key_fn, abstract, lower = programs(trainer, shard, keys)
    check_fits(abstract, shard.mesh.devices.size)  # before compiling or writing anything
    # The two big programs compile side by side (XLA compiles outside the GIL).
    score_lowered = lower["score"]()
    with ThreadPoolExecutor(1) as pool:
        score_future = pool.submit(score_lowered.compile)
        learn_c = lower["learn"]().compile()
        score_c = score_future.result()
    metrics_path = run_dir / "metrics.jsonl"
    if resume:
        state, meta = checkpoint.restore(run_dir / CHECKPOINT, abstract)
        state = distributed.to_devices(state, shard)
        evals_done, elapsed = meta["evals"], meta["wall_s"]
        timings = meta["timings"]
        # the first session's command is the run's; each resume is listed after it
        resumes = [*meta.get("resumes", []), command]
        command = meta.get("command", command)
        if main:
            _truncate_metrics(metrics_path, evals_done)
    else:
        resumes = []
        if main:
            run_dir.mkdir(parents=True, exist_ok=True)
            metrics_path.unlink(missing_ok=True)  # of a start that died before its checkpoint
            _write_json(run_dir / "config.json", to_dict(cfg))
            custom = [name for name, part in (("env", env), ("controllers", controllers))
                      if part is not None]
            if custom:
                _write_json(run_dir / CUSTOM_PARTS_FILE, {
                    "passed_to_runner_run": custom,
                    "note": "not built from config.json; continue this run from Python with the "
                            "same ones: runner.run(cfg, run_dir, resume=True, ...)"})
        state = init_fn(keys)
        evals_done, elapsed = 0, 0.0
    jax.block_until_ready(state)
    timings["compile_s"] += time.perf_counter() - t0
    say(f"compiled in {time.perf_counter() - t0:.0f} s")
    start_wall = t0  # wall-clock counts from this process start, plus earlier sessions

    stop = min(cfg.num_evals, cfg.stop_after) if cfg.stop_after else cfg.num_evals
    # checkpoint_every=0: no checkpoints (a state too big to save); a run stopped early then
    # ends like a finished one, with the final test of its best parameters so far
    saving = cfg.checkpoint_every > 0
    bar = _progress(cfg, evals_done) if main else None
    if overlap:
        record_pending_fn = jax.jit(jax.vmap(trainer.record_pending), donate_argnums=0,
                                    out_shardings=shard)
        # the actor and key of each seed's oldest evaluation under way
        oldest_fn = jax.jit(jax.vmap(trainer.first_pending), out_shardings=shard)

    def write_rows(rec: PeriodRecord, evals: int) -> None:
        rec = jax.block_until_ready(rec)  # the period's wall-clock ends with its results
        rows = _rows(cfg, rec, evals, elapsed + time.perf_counter() - start_wall)
        if main:
            with metrics_path.open("a") as f:
                f.write("".join(json.dumps(r) + "\n" for r in rows))
        if bar is not None:
            bar.set_postfix_str(
                f"eval {np.mean([r['eval_success'] for r in rows]):.0%} "
                f"train {np.mean([r['train_success'] for r in rows]):.0%} "
                f"eps {rows[0]['epsilon']:.2f}", refresh=False)

    # With overlap the row of period k is written after period k + eval_slots (its evaluation
    # ran during the periods between); before a checkpoint the evaluations under way finish on
    # their own, oldest first, so a checkpoint never holds one and `evals_done` periods always
    # have their rows.
    slots, pending = trainer.eval_slots, 0  # evaluations under way
    since_ckpt = 0
    t_loop = time.perf_counter()
    t_period, period_s, save_s = t_loop, 0.0, 0.0
    while evals_done < stop:
        if overlap:
            state, rec = learn_c(state)
            if pending == slots:  # the oldest evaluation finished with this period
                write_rows(rec, evals_done - slots + 1)
            pending = min(pending + 1, slots)
        else:
            state, learn_metrics = learn_c(state)
            sums = score_c(state.agent.actor_params, eval_key_fn(state))
            state, rec = record_fn(state, learn_metrics, sums)
            write_rows(rec, evals_done + 1)
        evals_done += 1
        since_ckpt += 1
        if bar is not None:
            bar.update(cfg.steps_per_eval)
        now = time.perf_counter()
        period_s, t_period = now - t_period, now
        if evals_done < stop and _out_of_time(cfg, now - t0, period_s, save_s):
            stop = evals_done
        if evals_done == stop or (saving and since_ckpt >= cfg.checkpoint_every):
            for i in range(pending):
                state, rec = record_pending_fn(state, score_c(*oldest_fn(state)))
                write_rows(rec, evals_done - pending + 1 + i)
            pending = 0
            timings["train_s"] += time.perf_counter() - t_loop
            t_loop = time.perf_counter()
            wall = elapsed + time.perf_counter() - start_wall
            if saving:
                checkpoint.save(run_dir / CHECKPOINT, state,
                                {"evals": evals_done, "wall_s": wall, "timings": timings,
                                 "command": command, "resumes": resumes})
            since_ckpt = 0
            t_period = time.perf_counter()
            save_s = t_period - t_loop
    if bar is not None:
        bar.close()
    if evals_done < cfg.num_evals and saving:
        return None

    t_test = time.perf_counter()
    test_keys = jax.jit(jax.vmap(trainer.test_keys), out_shardings=shard)(state)
    chunks = test_keys.shape[1]
    say(f"final test of the best parameters: {cfg.test_episodes} episodes per seed")
    sums = None
    for j in range(chunks):
        part = score_c(state.best_actor_params, test_keys[:, j])
        sums = part if sums is None else jax.tree.map(jnp.add, sums, part)
        if cfg.progress and main:
            jax.block_until_ready(sums)
            print(f"\r  test {(j + 1) * cfg.eval_episodes}/{cfg.test_episodes} episodes",
                  end="\n" if j + 1 == chunks else "", file=sys.stderr, flush=True)
    test = distributed.to_host(jax.vmap(trainer.test_record)(state, sums)._asdict())
    timings["test_s"] += time.perf_counter() - t_test
    wall = elapsed + time.perf_counter() - start_wall
    summary = _summary(cfg, test, timings, wall, command, shard.mesh.devices.size, evals_done)
    if resumes:
        summary["resumes"] = resumes
    # the best actor of every seed, for `python -m ddpgwb_jax.evaluate policy=<run dir>`
    checkpoint.save(run_dir / POLICY_FILE, state.best_actor_params, {"seeds": cfg.seeds})
    if main:
        _write_json(run_dir / "summary.json", summary)
    return summary


def device_bytes_limit() -> int | None:
    """Bytes JAX may allocate on the first local device (None where it does not say: CPU)."""
    stats = jax.local_devices()[0].memory_stats()
    return stats.get("bytes_limit") if stats else None


def check_fits(abstract, devices: int) -> None:
    """Raises ValueError (one line) when the training state alone exceeds a device's memory.

    The state (replay buffers above all: an image transition takes ~99.5 kB) is split evenly
    over the devices that hold the seeds.
    """
    limit = device_bytes_limit()
    need = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(abstract)) / devices
    if limit and need > limit:
        raise ValueError(
            f"the training state needs {need / 1e9:.1f} GB per device, more than the "
            f"{limit / 1e9:.1f} GB JAX may use on this {distributed.card()}; lower "
            "agent.buffer_size or seeds, or let JAX take more of the card "
            "(XLA_PYTHON_CLIENT_MEM_FRACTION, 0.75 by default)")


def _out_of_time(cfg: TrainConfig, session_s: float, period_s: float, save_s: float) -> bool:
    """Whether to stop now, before `cfg.stop_after_s` seconds of this session.

    It is time when two more periods (the next, and the evaluations still under way) and a
    checkpoint might end after the limit.

    Every process of a jax.distributed run takes process 0's answer, so all of them stop at the
    same period and save the checkpoint together.
    """
    if not cfg.stop_after_s:
        return False
    late = session_s + 2 * period_s + save_s > cfg.stop_after_s
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        late = bool(multihost_utils.broadcast_one_to_all(np.array(late)))
    return late


def _notice(on: bool):
    """A printer of one-line progress notices to stderr (or a no-op)."""

    def say(text: str) -> None:
        if on:
            print(text, file=sys.stderr, flush=True)

    return say


def _progress(cfg: TrainConfig, evals_done: int):
    if not cfg.progress:
        return None
    from tqdm import tqdm

    return tqdm(total=cfg.num_evals * cfg.steps_per_eval, initial=evals_done * cfg.steps_per_eval,
                unit="step", unit_scale=True, dynamic_ncols=True, mininterval=1.0,
                desc=f"{cfg.task} x{cfg.seeds} seeds")


def _summary(cfg: TrainConfig, test: dict, timings: dict, wall: float, command: str,
             devices: int, evals_done: int) -> dict:
    seeds = []
    for i in range(cfg.seeds):
        seeds.append({
            "seed": cfg.seed + i,
            "best_eval_success": round(float(test["best_eval_success"][i]), 4),
            "test_success": round(float(test["success"][i]), 4),
            "test_mean_steps": round(float(test["mean_steps"][i]), 2),
            "test_misbehaviour": round(float(test["misbehaviour"][i]), 4),
            "train_success": round(float(test["train_success"][i]), 4),
            "wall_s": round(wall, 1),  # seeds run together in one program
        })
    doc = {
        "card": distributed.card(),
        "date": datetime.date.today().isoformat(),
        "command": command,
        "task": cfg.task,
        "algo": cfg.algo,
        "env_steps_per_seed": evals_done * cfg.steps_per_eval,
        "test_episodes": cfg.test_episodes,
        "test_success_mean": round(float(np.mean(test["success"])), 4),
        "train_success_mean": round(float(np.mean(test["train_success"])), 4),
        "wall_s": round(wall, 1),
        "devices": devices,
        "timings_s": {k: round(v, 1) for k, v in timings.items()},
        "seeds": seeds,
    }
    if evals_done < cfg.num_evals:  # stopped early without checkpoints (checkpoint_every=0)
        doc["stopped_early"] = {"evaluations": evals_done, "of": cfg.num_evals,
                                "planned_env_steps_per_seed": cfg.num_evals * cfg.steps_per_eval}
    return doc
