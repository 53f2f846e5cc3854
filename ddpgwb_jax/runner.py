"""The host side of a training run: compile, loop over evaluation periods, write files.

Each evaluation period is one call of a compiled, seed-vmapped program; between calls the host
only copies the period's small record back, writes metrics rows, shows progress and, every
`checkpoint_every` periods, writes the whole state. Nothing here runs inside jit.
"""

import dataclasses
import json
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding

from ddpgwb_jax import checkpoint, distributed, run_files, tasks
from ddpgwb_jax.agent import registry
from ddpgwb_jax.config import DEFAULT_SESSION, Session, TrainConfig, to_dict
from ddpgwb_jax.distributed import seed_sharding
from ddpgwb_jax.names import CUSTOM_PARTS_FILE, POLICY_FILE
from ddpgwb_jax.training import PeriodRecord, Trainer, make_train, seed_keys

CHECKPOINT = "checkpoint.msgpack"
__all__ = ["CHECKPOINT", "programs", "run", "seed_sharding"]


def programs(trainer: Trainer, shard: NamedSharding, keys: jax.Array):
    """The jitted, seed-vmapped programs of a run, and how to lower its two big ones.

    Returns:
      (init_fn, eval_key_fn, abstract, lower): `abstract` is the shape of the training state
      (sharded like the state), and `lower["learn"]()` / `lower["score"]()` /
      `lower["init"]()` lower a period's program (its evaluation overlapped where
      `trainer.overlap`), a batch of test episodes and a new run's first state (which for
      DDPG w/BC + Demo collects its demos; the runner compiles it on its first call).
    """
    init_fn = jax.jit(jax.vmap(trainer.init), out_shardings=shard)
    learn_fn = jax.jit(jax.vmap(trainer.learn_overlapped if trainer.overlap else trainer.learn),
                       donate_argnums=0, out_shardings=shard)
    score_fn = jax.jit(jax.vmap(trainer.score), out_shardings=shard)
    eval_key_fn = jax.jit(jax.vmap(trainer.eval_key), out_shardings=shard)
    abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=shard),
                            jax.eval_shape(init_fn, keys))
    lower = {"learn": lambda: learn_fn.lower(abstract), "init": lambda: init_fn.lower(keys),
             "score": lambda: score_fn.lower(abstract.agent.actor_params,
                                             jax.eval_shape(eval_key_fn, abstract))}
    return init_fn, eval_key_fn, abstract, lower


@dataclasses.dataclass
class _Book:
    """A run's bookkeeping across its sessions (what a checkpoint's meta carries)."""

    evals_done: int = 0
    elapsed: float = 0.0  # wall-clock seconds of earlier sessions
    timings: dict = dataclasses.field(
        default_factory=lambda: {"compile_s": 0.0, "train_s": 0.0, "test_s": 0.0})
    command: str = ""  # the first session's command line
    resumes: list = dataclasses.field(default_factory=list)  # those of the later sessions

    def meta(self, wall: float) -> dict:
        return {"evals": self.evals_done, "wall_s": wall, "timings": self.timings,
                "command": self.command, "resumes": self.resumes}


class _Evaluations:
    """A period with its evaluation, separate or overlapped, behind one interface.

    `period(state, write)` trains one period and calls `write(rec)` for each evaluation that
    finished with it: its own (separate), or that of `eval_slots` periods earlier (overlapped,
    none in the first `eval_slots` periods). `finish(state, write)` ends the evaluations still
    under way on their own, oldest first, so that a checkpoint never holds one.
    """

    def __init__(self, progs: "_Programs"):
        self.p = progs
        self.pending = 0  # evaluations under way

    def period(self, state, write):
        p = self.p
        if p.trainer.overlap:
            state, rec = p.learn_c(state)
            if self.pending == p.trainer.eval_slots:  # the oldest finished with this period
                write(rec)
            self.pending = min(self.pending + 1, p.trainer.eval_slots)
            return state
        state, learn_metrics = p.learn_c(state)
        sums = p.score_c(state.agent.actor_params, p.eval_key_fn(state))
        state, rec = p.record(state, learn_metrics, sums)
        write(rec)
        return state

    def finish(self, state, write):
        p = self.p
        for _ in range(self.pending):
            state, rec = p.record_pending(state, p.score_c(*p.oldest(state)))
            write(rec)
        self.pending = 0
        return state


class _Programs(NamedTuple):
    """What a run builds and compiles before its first period (`_build`)."""

    trainer: Trainer
    shard: NamedSharding
    init_fn: Callable
    eval_key_fn: Callable
    abstract: Any  # the state's shapes
    learn_c: Callable  # a period (its evaluation overlapped where trainer.overlap)
    score_c: Callable  # a batch of test episodes
    saved_form: tuple  # (to_saved, saved abstract, from_saved): `_saved_form`
    record: Callable | None  # separate evaluations: a period's record
    record_pending: Callable | None  # overlapped: the oldest evaluation's record
    oldest: Callable | None  # overlapped: the actor and key of the oldest evaluation
    test_keys: Callable


# The programs of the last run in this process and what they were built from: a run with the
# same config (but for its first seed, which only picks the seed keys the programs are given),
# env, controllers and devices (a stopped run resumed or started again, the next seeds of a
# cell, from Python or a notebook) takes them instead of tracing and compiling them again.
# Tracing alone takes tens of seconds, and a trace made again may not match the persistent
# compile cache.
_LAST: dict = {}


def _build_key(cfg: TrainConfig, env, controllers, devices):
    key = (dataclasses.replace(cfg, seed=0), env,
           None if controllers is None else tuple(controllers), devices, jax.process_count(),
           tasks.TASKS.get(cfg.task), registry.ALGORITHMS.get(cfg.algo))
    try:
        hash(key)
    except TypeError:  # an env or controller that cannot be compared: build it anew
        return None
    return key


def _build(cfg: TrainConfig, env, controllers, devices,
           keys: jax.Array) -> tuple["_Programs", bool]:
    """(the run's programs, whether they were the last run's).

    `make_train` never reads `cfg.seed`: the seed keys are the programs' input (`seed_keys`);
    `keys` (sharded by `seed_sharding(cfg, devices)`) give only the state's shapes here.
    """
    key = _build_key(cfg, env, controllers, devices)
    if key is not None and _LAST.get("key") == key:
        progs = _LAST["programs"]
        distributed.check_fits(progs.abstract, progs.shard.mesh.devices.size)
        return progs, True
    _LAST.clear()  # the last run's programs go before this run's are built
    trainer = make_train(cfg, env, controllers)
    shard = seed_sharding(cfg, devices)  # every array below has the seed axis first
    init_fn, eval_key_fn, abstract, lower = programs(trainer, shard, keys)
    # before compiling or writing anything
    distributed.check_fits(abstract, shard.mesh.devices.size)
    # The two big programs compile side by side (XLA compiles outside the GIL).
    score_lowered = lower["score"]()
    with ThreadPoolExecutor(1) as pool:
        score_future = pool.submit(score_lowered.compile)
        learn_c = lower["learn"]().compile()
        score_c = score_future.result()
    vjit = lambda f, **kw: jax.jit(jax.vmap(f), out_shardings=shard, **kw)  # noqa: E731
    overlap = trainer.overlap
    progs = _Programs(
        trainer, shard, init_fn, eval_key_fn, abstract, learn_c, score_c,
        _saved_form(trainer, shard, abstract),
        None if overlap else vjit(trainer.record, donate_argnums=0),
        vjit(trainer.record_pending, donate_argnums=0) if overlap else None,
        vjit(trainer.first_pending) if overlap else None,
        vjit(trainer.test_keys))
    if key is not None:
        _LAST.update(key=key, programs=progs)
    return progs, False


def _saved_form(trainer: Trainer, shard: NamedSharding, abstract):
    """(to_saved, saved abstract, from_saved): what a checkpoint holds of the state.

    Image runs leave their frames out (a uint8 scalar in their place) and render them again
    from the qpos the state keeps when they resume (`training.frame_codec`); other runs save
    the state as it is.
    """
    if trainer.strip_frames is None:
        return (lambda s: s), abstract, (lambda s: s)
    strip = jax.jit(jax.vmap(trainer.strip_frames))
    saved = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=shard),
                         jax.eval_shape(strip, abstract))
    return strip, saved, jax.jit(jax.vmap(trainer.restore_frames), out_shardings=shard)


def _open(cfg: TrainConfig, run_dir: Path, resume: bool, command: str, custom: list,
          main: bool, abstract, start):
    """(state, book): restored from the checkpoint, or `start()` of a new run.

    A new run's directory gets its config.json (and a note of parts passed in from Python).
    """
    metrics_path = run_dir / "metrics.jsonl"
    if resume:
        state, meta = checkpoint.restore(run_dir / CHECKPOINT, abstract)
        book = _Book(meta["evals"], meta["wall_s"], meta["timings"],
                     meta.get("command", command), [*meta.get("resumes", []), command])
        if main:
            run_files.truncate_metrics(metrics_path, book.evals_done)
        return state, book
    if main:
        run_dir.mkdir(parents=True, exist_ok=True)
        metrics_path.unlink(missing_ok=True)  # of a start that died before its checkpoint
        run_files.write_json(run_dir / "config.json", to_dict(cfg))
        if custom:
            run_files.write_json(run_dir / CUSTOM_PARTS_FILE, {
                "passed_to_runner_run": custom,
                "note": "not built from config.json; continue this run from Python with the "
                        "same ones: runner.run(cfg, run_dir, resume=True, ...)"})
    return start(), _Book(command=command)


def run(cfg: TrainConfig, run_dir: Path, resume: bool = False, command: str = "",
        env=None, controllers=None, session: Session = DEFAULT_SESSION) -> dict | None:
    """Runs (or continues) a training run and writes its files.

    Args:
      cfg: the resolved config (what the run computes).
      run_dir: the run directory (created if new).
      resume: continue from `run_dir/checkpoint.msgpack`.
      command: the command line, recorded in the summary.
      env: replaces the task's env (tests use a toy env).
      controllers: replace the task's base controllers.
      session: how this session runs it: progress, checkpoints, stops, devices.

    Returns:
      The summary dict, or None when the run stopped early, checkpointed, at
      `session.stop_after` evaluations or before `session.stop_after_s` seconds. With
      `session.checkpoint_every` 0 a run that stops early is tested and summarised instead
      (the summary's `stopped_early`).
    """
    if resume:  # a damaged checkpoint is named before any work, not after the compile
        checkpoint.verify(run_dir / CHECKPOINT)
    main = distributed.is_main()  # only process 0 writes files
    say = run_files.notice(session.progress and main)
    say(f"building and compiling {cfg.task} {cfg.algo} x{cfg.seeds} seeds on "
        f"{distributed.card()} (minutes on a CPU the first time; cached after) ...")
    t0 = time.perf_counter()
    keys = distributed.to_devices(seed_keys(cfg), seed_sharding(cfg, session.devices))
    progs, reused = _build(cfg, env, controllers, session.devices, keys)
    custom = [name for name, part in (("env", env), ("controllers", controllers))
              if part is not None]
    to_saved, saved_abstract, from_saved = progs.saved_form
    state, book = _open(cfg, run_dir, resume, command, custom, main, saved_abstract,
                        lambda: progs.init_fn(keys))
    if resume:  # image runs render their frames again here
        state = from_saved(distributed.to_devices(state, progs.shard))
    jax.block_until_ready(state)
    book.timings["compile_s"] += time.perf_counter() - t0
    say(("took the programs of the last run in this process" if reused else "compiled")
        + f" in {time.perf_counter() - t0:.0f} s")
    state = _periods(cfg, session, run_dir, state, book, _Evaluations(progs), t0, main,
                     to_saved)
    if book.evals_done < cfg.num_evals and session.checkpoint_every > 0:
        return None
    return _final_test(cfg, session, run_dir, progs, state, book, t0, main)


def _periods(cfg: TrainConfig, session: Session, run_dir: Path, state, book: _Book,
             evaluations: _Evaluations, t0: float, main: bool, to_saved):
    """Trains period after period until the run's end or its stop; returns the state.

    Rows are written as evaluations finish (with overlap, a period's row after the
    `eval_slots` periods that carried its evaluation). Before each checkpoint the evaluations
    under way finish on their own, so a checkpoint never holds one and `evals_done` periods
    always have their rows.
    """
    metrics_path = run_dir / "metrics.jsonl"
    stop = min(cfg.num_evals, session.stop_after) if session.stop_after else cfg.num_evals
    # checkpoint_every=0: no checkpoints (a state too big to save); a run stopped early then
    # ends like a finished one, with the final test of its best parameters so far
    saving = session.checkpoint_every > 0
    bar = run_files.progress_bar(cfg, book.evals_done) if main and session.progress else None
    rows_done = book.evals_done

    def write(rec: PeriodRecord) -> None:
        nonlocal rows_done
        rec = jax.block_until_ready(rec)  # the period's wall-clock ends with its results
        rows_done += 1
        rows = run_files.metric_rows(cfg, rec, rows_done,
                                     book.elapsed + time.perf_counter() - t0)
        if main:
            with metrics_path.open("a") as f:
                f.write("".join(json.dumps(r) + "\n" for r in rows))
        if bar is not None:
            bar.set_postfix_str(
                f"eval {np.mean([r['eval_success'] for r in rows]):.0%} "
                f"train {np.mean([r['train_success'] for r in rows]):.0%} "
                f"eps {rows[0]['epsilon']:.2f}", refresh=False)

    since_ckpt = 0
    t_loop = time.perf_counter()
    t_period, period_s, save_s = t_loop, 0.0, 0.0
    while book.evals_done < stop:
        state = evaluations.period(state, write)
        book.evals_done += 1
        since_ckpt += 1
        if bar is not None:
            bar.update(cfg.steps_per_eval)
        now = time.perf_counter()
        period_s, t_period = now - t_period, now
        if book.evals_done < stop and _out_of_time(session, now - t0, period_s, save_s):
            stop = book.evals_done
        if book.evals_done == stop or (saving and since_ckpt >= session.checkpoint_every):
            state = evaluations.finish(state, write)
            book.timings["train_s"] += time.perf_counter() - t_loop
            t_loop = time.perf_counter()
            if saving:
                checkpoint.save(run_dir / CHECKPOINT, to_saved(state),
                                book.meta(book.elapsed + time.perf_counter() - t0))
            since_ckpt = 0
            t_period = time.perf_counter()
            save_s = t_period - t_loop
    if bar is not None:
        bar.close()
    return state


def _final_test(cfg: TrainConfig, session: Session, run_dir: Path, progs: _Programs, state,
                book: _Book, t0: float, main: bool) -> dict:
    """The final test of every seed's best actor; writes the policy and summary.json."""
    trainer, score_c, shard = progs.trainer, progs.score_c, progs.shard
    t_test = time.perf_counter()
    test_keys = progs.test_keys(state)
    chunks = test_keys.shape[1]
    run_files.notice(session.progress and main)(
        f"final test of the best parameters: {cfg.test_episodes} episodes per seed")
    sums = None
    for j in range(chunks):
        part = score_c(state.best_actor_params, test_keys[:, j])
        sums = part if sums is None else jax.tree.map(jnp.add, sums, part)
        if session.progress and main:
            jax.block_until_ready(sums)
            print(f"\r  test {(j + 1) * cfg.eval_episodes}/{cfg.test_episodes} episodes",
                  end="\n" if j + 1 == chunks else "", file=sys.stderr, flush=True)
    test = distributed.to_host(jax.vmap(trainer.test_record)(state, sums)._asdict())
    book.timings["test_s"] += time.perf_counter() - t_test
    wall = book.elapsed + time.perf_counter() - t0
    summary = run_files.summary(cfg, test, book.timings, wall, book.command,
                                shard.mesh.devices.size, book.evals_done)
    if book.resumes:
        summary["resumes"] = book.resumes
    # the best actor of every seed, for `python -m ddpgwb_jax.evaluate policy=<run dir>`
    checkpoint.save(run_dir / POLICY_FILE, state.best_actor_params, {"seeds": cfg.seeds})
    if main:
        run_files.write_json(run_dir / "summary.json", summary)
    return summary

def _out_of_time(session: Session, session_s: float, period_s: float, save_s: float) -> bool:
    """Whether to stop now, before `session.stop_after_s` seconds of this session.

    It is time when two more periods (the next, and the evaluations still under way) and a
    checkpoint might end after the limit.

    Every process of a jax.distributed run takes process 0's answer, so all of them stop at the
    same period and save the checkpoint together.
    """
    if not session.stop_after_s:
        return False
    late = session_s + 2 * period_s + save_s > session.stop_after_s
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        late = bool(multihost_utils.broadcast_one_to_all(np.array(late)))
    return late
