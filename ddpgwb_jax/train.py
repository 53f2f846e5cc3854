"""Train DDPGwB on a task, over one or many seeds in one program.

  python -m ddpgwb_jax.train task=stacking seeds=5 total_steps=200000 agent.bc_lambda=0.02
  python -m ddpgwb_jax.train preset=quick                     # a few minutes on a laptop CPU
  python -m ddpgwb_jax.train resume=runs/stacking-ddpgwb-20261213-230000

Settings are of two kinds (`ddpgwb_jax/config.py`): what the run computes, saved in its
`config.json`, and how this session runs it (`run_dir`, `resume`, `progress`,
`checkpoint_every`, `stop_after`, `stop_after_s`, `devices`), which a resumed run may set anew.

A run directory gets `config.json` (the resolved config), `metrics.jsonl` (one row per
evaluation and seed), `checkpoint.msgpack` (the whole training state of every seed: parameters,
optimiser states, targets, replay buffer, envs, counters and keys) and, at the end,
`summary.json`. A resumed run continues from the checkpoint to the same result as an
uninterrupted run on the same device.
"""

from ddpgwb_jax import _xla

_xla.configure()

import datetime  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

from ddpgwb_jax.cli import HELP_WORDS, guarded  # noqa: E402
from ddpgwb_jax.config import (  # noqa: E402
    DEFAULT_SESSION,
    Session,
    TrainConfig,
    for_session,
    from_dict,
    resolve_run,
)
from ddpgwb_jax.names import CUSTOM_PARTS_FILE  # noqa: E402

# Files a run directory holds before its first checkpoint: a new start may replace them.
_REPLACEABLE = {"config.json", "metrics.jsonl", CUSTOM_PARTS_FILE}
# XLA:CPU stalls, idle, on MJX batches of about 100 envs and more (README, "On CPU").
CPU_MAX_ENVS = 80


class Finished(Exception):
    """`resume=` of a run that already has its summary: nothing to do."""


def _writable_dir(run_dir: Path) -> None:
    """Refuses a run directory that is a file or cannot be created or written."""
    if run_dir.exists() and not run_dir.is_dir():
        raise NotADirectoryError(f"run_dir {run_dir} is a file, not a directory")
    probe = run_dir if run_dir.exists() else run_dir.parent
    while not probe.exists():  # the default runs/ (and its parents) are created
        probe = probe.parent
    if not probe.is_dir():
        raise NotADirectoryError(f"run_dir {run_dir}: {probe} is a file, not a directory")
    try:  # a real write: permission bits say nothing for root or on special file systems
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as err:
        raise PermissionError(f"run_dir {run_dir}: cannot write in {probe} "
                              f"({err.strerror or err})") from None


def _started_only(run_dir: Path) -> bool:
    """A run directory whose run died before its first checkpoint (or an empty one)."""
    return {p.name for p in run_dir.iterdir()} <= _REPLACEABLE


def parse_args(argv: list[str],
               check_empty: bool = True) -> tuple[TrainConfig, Session, Path, bool]:
    """Resolves the config, this session's settings and the run directory before any work.

    Returns:
      (config, session, run directory, resuming).

    Raises:
      ValueError / FileNotFoundError / NotADirectoryError / PermissionError: one line saying
        what is wrong and what is valid.
      Finished: `resume=` of a finished run.
    """
    resume = [a.partition("=")[2] for a in argv if a.startswith("resume=")]
    if resume:
        run_dir = Path(resume[-1])
        rest = [a for a in argv if not a.startswith("resume=")]
        session = for_session(rest)  # a bad argument fails before the files are read
        if not (run_dir / "config.json").is_file():
            raise FileNotFoundError(f"not a run directory (no config.json): {run_dir}")
        summary = run_dir / "summary.json"
        done = json.loads(summary.read_text()) if summary.is_file() else {}
        if done and "stopped_early" not in done:
            raise Finished(f"{run_dir} has finished (test success "
                           f"{done['test_success_mean']:.2%}); nothing to resume: its results "
                           f"are in {summary}")
        if not (run_dir / "checkpoint.msgpack").is_file():
            raise FileNotFoundError(
                f"no checkpoint to resume from in {run_dir}: it stopped before its first one; "
                "start it again with its original command (its files will be replaced)")
        if (run_dir / CUSTOM_PARTS_FILE).is_file():
            raise ValueError(f"{run_dir} was trained with an env or base controllers passed to "
                             "runner.run, which the CLI cannot rebuild; resume it from Python with "
                             "the same ones (runner.run(cfg, run_dir, resume=True, ...))")
        cfg = from_dict(json.loads((run_dir / "config.json").read_text()))
        _writable_dir(run_dir)  # the checkpoint itself is verified first thing by runner.run
        return cfg, session, run_dir, True
    cfg, session = resolve_run(argv)
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir = Path(session.run_dir or f"runs/{cfg.task}-{cfg.algo}-{stamp}")
    if session.run_dir and not run_dir.parent.exists():  # the default runs/ is created
        raise FileNotFoundError(f"parent folder of run_dir does not exist: {run_dir.parent}")
    _writable_dir(run_dir)
    if check_empty and run_dir.exists() and not _started_only(run_dir):
        raise ValueError(f"run directory {run_dir} is not empty; pass resume={run_dir} to continue "
                         "it or another run_dir=")
    return cfg, session, run_dir, False


def check_host(cfg: TrainConfig, session: Session = DEFAULT_SESSION) -> None:
    """Checks what needs the backend (devices, the CPU's batch limit), before compiling."""
    import jax

    if session.devices != "all" and int(session.devices) > jax.local_device_count():
        raise ValueError(f"devices={session.devices}, but this host has "
                         f"{jax.local_device_count()} {jax.default_backend()} device(s)")
    envs = cfg.num_envs * cfg.seeds
    if jax.default_backend() == "cpu" and envs > CPU_MAX_ENVS:
        raise ValueError(f"num_envs x seeds = {envs} envs in one MJX batch stall XLA:CPU (at most "
                         f"{CPU_MAX_ENVS} on the CPU); use preset=fast (30 envs per seed) or "
                         "preset=quick, or fewer seeds")


def usage() -> str:
    """The --help text: settings with defaults and descriptions, presets, examples."""
    from ddpgwb_jax.cli import settings_help
    from ddpgwb_jax.config import _PRESETS

    presets = [f"  preset={name:<6} " + (", ".join(f"{k}={v}" for k, v in values.items())
                                         or "the defaults below")
               for name, values in _PRESETS.items()]
    return "\n".join([
        "usage: python -m ddpgwb_jax.train [key=value ...]", "",
        (__doc__ or "").strip().splitlines()[0], "",
        "examples:",
        "  python -m ddpgwb_jax.train preset=quick                 # a few minutes on a CPU",
        "  python -m ddpgwb_jax.train task=cup_cup seeds=5 preset=wide   # a GPU",
        "  python -m ddpgwb_jax.train resume=runs/stacking-ddpgwb-20261213-230000", "",
        "presets (applied first, then the other settings):", *presets, "",
        "what the run computes (key=default  description; saved in config.json):",
        *settings_help(TrainConfig()), "",
        "how this session runs it (a resumed run may set these anew):",
        *settings_help(Session())])


def _main(argv: list[str]) -> int:
    if any(a in HELP_WORDS for a in argv):
        print(usage())
        return 0
    from ddpgwb_jax import distributed  # a multi-process launch joins its peers first

    main_process = not distributed.maybe_initialize() or distributed.is_main()
    try:
        cfg, session, run_dir, resuming = parse_args(argv, check_empty=main_process)
    except Finished as done:
        print(done)
        return 0
    check_host(cfg, session)
    from ddpgwb_jax import checkpoint
    from ddpgwb_jax.runner import CHECKPOINT, run

    command = "python -m ddpgwb_jax.train " + " ".join(argv)
    summary = run(cfg, run_dir, resume=resuming, command=command, session=session)
    if summary is None:
        done = checkpoint.read_meta(run_dir / CHECKPOINT)["evals"]
        print(f"stopped after {done} of {cfg.num_evals} evaluations; continue with "
              f"resume={run_dir}")
        return 0
    if "stopped_early" in summary:
        early = summary["stopped_early"]
        print(f"stopped after {early['evaluations']} of {early['of']} evaluations without "
              "checkpoints (checkpoint_every=0); tested the best parameters so far")
    print(json.dumps({k: summary[k] for k in ("test_success_mean", "wall_s")}))
    print(closing_line(cfg, summary))
    print(f"wrote {run_dir / 'summary.json'}")
    return 0


def closing_line(cfg: TrainConfig, summary: dict) -> str:
    """The run's test success beside the base controller's and the paper-budget DDPGwB cell's.

    Both come from the repository's Table 1 result files (`results/table1/<task>/`), when the
    checkout has them; for a run with the finger pads apart (`pad_gap`), from the pad-gap
    experiment's (`results/pad_gap/<task>/`), measured with that geometry.
    """
    table = "pad_gap" if cfg.pad_gap else "table1"
    cells = Path(__file__).resolve().parents[1] / "results" / table / cfg.task

    def tested(method: str) -> str | None:
        files = sorted((cells / method).glob("seed*.json"))
        if not files:
            return None
        values = [json.loads(f.read_text())["test"]["test_success"] for f in files]
        return f"{sum(values) / len(values):.1%} ({len(values)} seed{'s' * (len(values) > 1)})"

    steps = summary["env_steps_per_seed"]
    base, full = tested("base"), tested("ddpgwb")
    line = f"{cfg.algo} on {cfg.task}: {summary['test_success_mean']:.1%} test success after " \
           f"{steps:,} env steps per seed"
    line += f"; its base controller tests at {base}" if base else \
        f"; the base controller's cell is not measured yet (results/{table}/)"
    line += f"; DDPGwB at the paper's budget (200,000 steps) tests at {full}" if full else \
        "; DDPGwB at the paper's budget is not measured yet"
    if cfg.ls_iterations and (base or full):
        line += " (those cells with the scene's line search)"
    return line


main = guarded(_main, "train")


if __name__ == "__main__":
    sys.exit(main())
