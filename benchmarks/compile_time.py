"""Seconds to compile the programs of a run: a period (learn), a test (score), a start (init).

  python benchmarks/compile_time.py [--task stacking] [--seeds 1] [--programs learn,score,init]
                                    [--side-by-side]
                                    [key=value ...]

The programs are the runner's (`ddpgwb_jax.runner.programs`: a period, a batch of test
episodes, and a new run's first state, which for DDPG w/BC + Demo collects its demos), lowered
and compiled one after the other with the persistent compile cache off, so every figure is a
cold compile (its lowering included). With `--side-by-side` the same programs are then lowered
again and compiled all at once, one thread each (XLA compiles outside the GIL), and the row also
holds that pass's wall-clock: whether this host gains from compiling them together; with learn,
score and init also the runner's order (learn and score at once, then init).
Extra `key=value` arguments are training overrides. Appends a row to
results/benchmarks/compile_time.json (the git revision, or `$DDPGWB_REVISION` where the tree has
no git).
"""

import argparse
import datetime
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

import jax  # noqa: E402

from ddpgwb_jax.config import resolve  # noqa: E402
from ddpgwb_jax.distributed import card  # noqa: E402
from ddpgwb_jax.runner import programs, seed_sharding  # noqa: E402
from ddpgwb_jax.training import make_train, seed_keys  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _together(lower: dict, names: list) -> float:
    """Seconds to lower and compile the programs `names` anew, side by side, as the runner does.

    Each program's compile starts in its own thread once it is lowered (tracing holds the GIL),
    so the next one is traced while the earlier ones compile; lowering is timed, as in the
    one-after-the-other figures.
    """
    jax.clear_caches()  # else compiles made before are found in memory
    t0 = time.perf_counter()
    with ThreadPoolExecutor(len(names)) as pool:
        futures = [pool.submit(lower[name]().compile) for name in names]
        for future in futures:
            future.result()
    return time.perf_counter() - t0


def main() -> None:
    """Parses the arguments, compiles the chosen programs, prints and appends their times."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="stacking")
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--programs", default="learn,score", help="which of learn, score, init")
    parser.add_argument("--side-by-side", action="store_true",
                        help="then compile the programs again, all at once, and time that too")
    parser.add_argument("--out", default=str(ROOT / "results" / "benchmarks" / "compile_time.json"))
    args, overrides = parser.parse_known_args()
    wanted = args.programs.split(",")
    if any(p not in ("learn", "score", "init") for p in wanted):
        parser.error(f"--programs takes some of learn, score, init, got {args.programs!r}")
    jax.config.update("jax_enable_compilation_cache", False)
    try:
        cfg = resolve([f"task={args.task}", f"seeds={args.seeds}", *overrides])
    except ValueError as err:
        parser.error(str(err))
    trainer = make_train(cfg)
    shard = seed_sharding(cfg)
    lower = programs(trainer, shard, jax.device_put(seed_keys(cfg), shard))[3]
    row = {"task": args.task, "seeds": args.seeds, "overrides": overrides,
           "eval_overlap": trainer.overlap}
    for name in wanted:
        t0 = time.perf_counter()
        lower[name]().compile()
        row[f"{name}_compile_s"] = round(time.perf_counter() - t0, 1)
    if args.side_by_side:
        passes = {"side_by_side_s": [wanted]}
        if {"learn", "score", "init"} <= set(wanted):  # the runner's order: two, then init
            passes["runner_order_s"] = [["learn", "score"], ["init"]]
        for field, groups in passes.items():
            row[field] = round(sum(_together(lower, group) for group in groups), 1)
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                         text=True).stdout.strip() or os.environ.get("DDPGWB_REVISION", "")
    row.update(card=card(), date=str(datetime.date.today()),
               revision=rev, command="python benchmarks/compile_time.py " + " ".join(sys.argv[1:]))
    print(f"{row['card']}\n| program | compile s |\n|---|---|")
    for name in wanted:
        print(f"| {name} | {row[name + '_compile_s']} |")
    if args.side_by_side:
        print(f"| all at once | {row['side_by_side_s']} (one after the other: "
              f"{sum(row[n + '_compile_s'] for n in wanted):.1f}) |")
        if "runner_order_s" in row:
            print(f"| learn and score at once, then init | {row['runner_order_s']} |")
    out = Path(args.out)
    rows = json.loads(out.read_text()) if out.is_file() else []
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows + [row], indent=2) + "\n")


if __name__ == "__main__":
    main()
