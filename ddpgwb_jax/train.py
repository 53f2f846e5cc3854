"""Train DDPGwB on a task, over one or many seeds in one program.

  python -m ddpgwb_jax.train task=stacking seeds=5 total_steps=200000 agent.bc_lambda=0.02
  python -m ddpgwb_jax.train preset=quick                     # a few minutes on a laptop CPU
  python -m ddpgwb_jax.train resume=runs/stacking-ddpgwb-20261213-230000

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
from pathlib import Path  # noqa: E402

from ddpgwb_jax.config import TrainConfig, for_session, from_dict, resolve  # noqa: E402
from ddpgwb_jax.names import CUSTOM_PARTS_FILE  # noqa: E402


def parse_args(argv: list[str], check_empty: bool = True) -> tuple[TrainConfig, Path, bool]:
    """Resolves the config and the run directory before any work.

    Returns:
      (config, run directory, resuming).

    Raises:
      ValueError / FileNotFoundError: one line saying what is wrong and what is valid.
    """
    resume = [a.partition("=")[2] for a in argv if a.startswith("resume=")]
    if resume:
        run_dir = Path(resume[-1])
        rest = [a for a in argv if not a.startswith("resume=")]
        for_session(TrainConfig(), rest)  # a bad argument fails before the files are read
        if not (run_dir / "config.json").is_file():
            raise FileNotFoundError(f"not a run directory (no config.json): {run_dir}")
        if not (run_dir / "checkpoint.msgpack").is_file():
            raise FileNotFoundError(f"no checkpoint to resume from in {run_dir}")
        if (run_dir / CUSTOM_PARTS_FILE).is_file():
            raise ValueError(f"{run_dir} was trained with an env or base controllers passed to "
                             "runner.run, which the CLI cannot rebuild; resume it from Python with "
                             "the same ones (runner.run(cfg, run_dir, resume=True, ...))")
        cfg = for_session(from_dict(json.loads((run_dir / "config.json").read_text())), rest)
        return cfg, run_dir, True
    cfg = resolve(argv)
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir = Path(cfg.run_dir or f"runs/{cfg.task}-{cfg.algo}-{stamp}")
    if check_empty and run_dir.exists() and any(run_dir.iterdir()):
        raise ValueError(f"run directory {run_dir} is not empty; pass resume={run_dir} to continue "
                         "it or another run_dir=")
    if cfg.run_dir and not run_dir.parent.exists():  # the default runs/ is created
        raise FileNotFoundError(f"parent folder of run_dir does not exist: {run_dir.parent}")
    return cfg, run_dir, False


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    argv = sys.argv[1:] if argv is None else argv
    try:
        from ddpgwb_jax import distributed  # a multi-process launch joins its peers first

        main_process = not distributed.maybe_initialize() or distributed.is_main()
        cfg, run_dir, resuming = parse_args(argv, check_empty=main_process)
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from ddpgwb_jax import checkpoint
    from ddpgwb_jax.runner import CHECKPOINT, run

    command = "python -m ddpgwb_jax.train " + " ".join(argv)
    try:
        summary = run(cfg, run_dir, resume=resuming, command=command)
    except (ValueError, FileNotFoundError) as err:  # e.g. a checkpoint of another config
        print(f"error: {err}", file=sys.stderr)
        return 2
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
    print(f"wrote {run_dir / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
