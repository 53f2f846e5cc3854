"""The experiments of the paper as cells, and a resumable runner that fills them in.

A cell is one (experiment, task, method); each of its seeds has a result file
`results/<experiment>/<task>/<method>/seed<k>.json` (per-seed test figures, the learning curve,
the resolved config, git revision, card, date, wall-clock). Seeds whose file exists are skipped;
the missing seeds of a cell train together in one vmapped run, whose directory
(`.../runs/s<first>x<count>`) keeps the metrics, the summary and the best actors; a run that was
interrupted there is resumed from its checkpoint. So the whole set accumulates over several
shorter GPU sessions:

  python experiments/run.py all --missing      # what is left
  python experiments/run.py table1 --tasks stacking --max-runs 2
"""

import dataclasses
import json
import shutil
import time
from pathlib import Path
from typing import Callable

from ddpgwb_jax.names import TASK_NAMES
from ddpgwb_jax.provenance import git_revision

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
TASKS = TASK_NAMES  # the registered tasks (ddpgwb_jax/tasks/)
SEEDS = 5


@dataclasses.dataclass(frozen=True)
class Cell:
    experiment: str
    task: str
    method: str  # a name in the results tree
    overrides: tuple[str, ...] = ()  # TrainConfig overrides (training cells)
    controller: str = ""  # base-controller cells: the variant evaluated (no training)
    episode_length: int = 100
    seeds: int = SEEDS
    pad_gap: float = 0.0  # base-controller cells: the closed pads' distance (training: overrides)

    @property
    def folder(self) -> Path:
        return RESULTS / self.experiment / self.task / self.method

    def result(self, seed: int) -> Path:
        return self.folder / f"seed{seed}.json"

    def missing(self) -> list[int]:
        return [s for s in range(self.seeds) if not self.result(s).is_file()]


TABLE1_METHODS = {
    "her": ("algo=her",),
    "ddpgfd": ("algo=ddpgfd",),
    "residual": ("algo=residual",),
    "ddpgwb": ("algo=ddpgwb",),
}
# 1e6 steps of 140-step episodes, tested every 30 episodes' worth of steps (SPEC §5); collected
# wide (200 envs per seed, the update-to-data ratio unchanged), which halves stacking's training
# time on a GPU against the default preset
ENSEMBLE = ("preset=wide", "total_steps=1000000", "episode_length=140", "eval_every=4200")
IMAGE = ("obs=image", "total_steps=400000", "update_ratio=0.5", "agent.buffer_size=100000")
# The closed finger pads 2 cm apart (`pad_gap`, docs/controllers.md): an estimate of the
# reference's fingertips, which do not meet when closed; the scenes' default is 0 (touching).
PAD_GAP = 0.02


def table1(tasks) -> list[Cell]:
    cells = []
    for t in tasks:
        cells += [Cell("table1", t, m, o) for m, o in TABLE1_METHODS.items()]
        cells.append(Cell("table1", t, "base", controller="default", seeds=1))
    return cells


def ensemble(tasks) -> list[Cell]:
    del tasks  # the paper's ensemble experiment is one task: cup-cup (SPEC §2)
    cells = [Cell("ensemble", "cup_cup", f"base_{v}", controller=v, episode_length=140, seeds=1)
             for v in ("base0", "base1")]
    for name, ctrl in (("ddpgwb_base0", "[base0]"), ("ddpgwb_base1", "[base1]"),
                       ("ddpgwb_base01", "[base0,base1]")):
        cells.append(Cell("ensemble", "cup_cup", name, (*ENSEMBLE, f"agent.controllers={ctrl}"),
                          episode_length=140))
    return cells


def no_target_actor(tasks) -> list[Cell]:
    # "with" is table1's DDPGwB cell (the default keeps the target actor)
    return [c for t in tasks for c in (
        Cell("table1", t, "ddpgwb", TABLE1_METHODS["ddpgwb"]),
        Cell("no_target_actor", t, "without_target", ("algo=ddpgwb", "agent.target_actor=false")))]


def pad_gap(tasks) -> list[Cell]:
    # table1's cells and the no-target-actor ablation's own, each with the gap
    plain = table1(tasks) + [c for c in no_target_actor(tasks) if c.experiment != "table1"]
    return [dataclasses.replace(c, experiment="pad_gap", pad_gap=PAD_GAP) if c.controller
            else dataclasses.replace(c, experiment="pad_gap",
                                     overrides=(*c.overrides, f"pad_gap={PAD_GAP}"))
            for c in plain]


def images(tasks) -> list[Cell]:
    return [Cell("images", t, "ddpgwb_image", IMAGE) for t in tasks]


# learning_curves plots table1's training runs: the same cells, no runs of its own
EXPERIMENTS: dict[str, Callable] = {"table1": table1, "learning_curves": table1,
                                    "ensemble": ensemble, "no_target_actor": no_target_actor,
                                    "images": images, "pad_gap": pad_gap}


def _write(path: Path, doc: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    tmp.replace(path)


def _groups(seeds: list[int], size: int = 0) -> list[tuple[int, int]]:
    """Contiguous runs of seeds as (first, count): [0, 1, 3] -> [(0, 2), (3, 1)].

    With `size` > 0 no run holds more than `size` seeds: [0, 1, 2], 2 -> [(0, 2), (2, 1)].
    """
    out = []
    for s in seeds:
        if out and out[-1][0] + out[-1][1] == s and not (size and out[-1][1] >= size):
            out[-1] = (out[-1][0], out[-1][1] + 1)
        else:
            out.append((s, 1))
    return out


def live_run_dir(cell: Cell, first: int, count: int, work_dir: Path | None = None) -> Path:
    """Where a cell's run of seeds first..first+count-1 trains (and is resumed from)."""
    name = f"s{first}x{count}"
    return (Path(work_dir) / cell.experiment / cell.task / cell.method / name if work_dir
            else cell.folder / "runs" / name)


def resumable_from(run_dir: Path) -> int:
    """Evaluations an interrupted run's checkpoint holds (0: no run to resume there)."""
    from ddpgwb_jax import checkpoint, runner

    ckpt = run_dir / runner.CHECKPOINT
    if not (ckpt.is_file() and (run_dir / "config.json").is_file()):
        return 0
    return checkpoint.read_meta(ckpt)["evals"]


def run_training(cell: Cell, first: int, count: int, extra: tuple[str, ...] = (),
                 progress: bool = True, env=None, controllers=None,
                 work_dir: Path | None = None) -> None:
    """Trains seeds first..first+count-1 of a cell in one run and writes their result files.

    The run lives in the cell's folder (`runs/s<first>x<count>`) unless `work_dir` is given: then
    it runs (and is resumed) under `work_dir/<experiment>/<task>/<method>/`, and only a finished
    run's files, without its checkpoint, are copied into the cell's folder.
    """
    from ddpgwb_jax import runner
    from ddpgwb_jax.config import for_session, from_dict, resolve_run, session_overrides, to_dict

    kept = live_run_dir(cell, first, count)
    run_dir = live_run_dir(cell, first, count, work_dir)
    argv = [f"task={cell.task}", *cell.overrides, *extra, f"seed={first}", f"seeds={count}",
            f"progress={str(progress).lower()}"]
    command = "python -m ddpgwb_jax.train " + " ".join(argv)
    resume = resumable_from(run_dir) > 0
    cfg, session = resolve_run(argv)
    if resume:  # the saved config, with this call's session settings (stop, progress)
        cfg = from_dict(json.loads((run_dir / "config.json").read_text()))
        session = for_session(session_overrides(argv))
    else:
        if run_dir.exists():
            shutil.rmtree(run_dir)  # a run that died before its first checkpoint
    summary = runner.run(cfg, run_dir, resume=resume, command=command, env=env,
                         controllers=controllers, session=session)
    if summary is None:
        return  # stopped early (stop_after, stop_after_s): resumed next time
    if "stopped_early" in summary:  # checkpoint_every=0: not a result, and nothing to resume
        print(f"{cell.experiment}/{cell.task}/{cell.method}: stopped after "
              f"{summary['stopped_early']['evaluations']} of {summary['stopped_early']['of']} "
              f"evaluations without checkpoints; no result written ({run_dir} holds its files)")
        return
    (run_dir / runner.CHECKPOINT).unlink(missing_ok=True)  # large; the results are written
    if run_dir != kept:
        if kept.exists():
            shutil.rmtree(kept)
        shutil.copytree(run_dir, kept)
    write_seed_results(cell, kept, to_dict(cfg), summary, command, git_revision())


def write_seed_results(cell: Cell, run_dir: Path, cfg: dict, summary: dict, command: str,
                       git: str) -> None:
    """Splits a finished run's summary and metrics into the cell's per-seed result files."""
    rows = [json.loads(ln) for ln in (run_dir / "metrics.jsonl").read_text().splitlines() if ln]
    meta = {"experiment": cell.experiment, "task": cell.task, "method": cell.method,
            "git_revision": git, "card": summary["card"], "date": summary["date"],
            "command": command, "run_dir": str(run_dir.relative_to(ROOT))
            if run_dir.is_relative_to(ROOT) else str(run_dir),
            "wall_s": summary["wall_s"], "seeds_in_run": len(summary["seeds"]),
            "timings_s": summary["timings_s"], "config": cfg}
    for s in summary["seeds"]:
        curve = [{k: v for k, v in r.items() if k != "seed"}
                 for r in rows if r["seed"] == s["seed"]]
        _write(cell.result(s["seed"]), {**meta, "seed": s["seed"], "test": s, "curve": curve})


# a config setting that changes how a run is made, not what it computes (the session's own
# settings are not in config.json at all)
RUN_ONLY = ("eval_overlap",)


def import_run(cell: Cell, run_dir: Path, extra: tuple[str, ...] = ()) -> list[int]:
    """Adopts a finished run made outside the runner (e.g. by the training CLI) into a cell.

    The run's config must equal the cell's with `extra` (the runner's --set overrides) applied
    (same task, overrides and seeds) up to RUN_ONLY. A run outside the cell's folder is copied
    there, without its checkpoint, as the runner keeps its own runs. The result files keep the
    git revision the run's summary names. Returns the seeds written. Raises ValueError when it
    does not match or has not finished.
    """
    from ddpgwb_jax.config import from_dict, resolve_run, to_dict

    for name in ("config.json", "summary.json", "metrics.jsonl"):
        if not (run_dir / name).is_file():
            raise ValueError(f"{run_dir} holds no {name}: not a finished run")
    summary = json.loads((run_dir / "summary.json").read_text())
    early = summary.get("stopped_early")
    if early:
        raise ValueError(f"{run_dir} stopped after {early['evaluations']} of {early['of']} "
                         "evaluations: not a finished run")

    def as_saved(cfg) -> dict:  # tuples become lists, as in config.json
        return json.loads(json.dumps(to_dict(cfg)))

    # A setting added after the run was made takes its default, as it would on resume.
    saved = as_saved(from_dict(json.loads((run_dir / "config.json").read_text())))
    want = as_saved(resolve_run(
        [f"task={cell.task}", *cell.overrides, *extra, f"seed={saved['seed']}",
         f"seeds={saved['seeds']}"])[0])
    diff = [k for k in want if k not in RUN_ONLY and want[k] != saved.get(k)]
    if diff:
        raise ValueError(f"{run_dir} differs from {cell.experiment}/{cell.task}/{cell.method} in "
                         f"{diff[0]}: {saved.get(diff[0])!r} vs {want[diff[0]]!r}")
    kept = live_run_dir(cell, saved["seed"], saved["seeds"])
    if run_dir.resolve() != kept.resolve() and not run_dir.is_relative_to(ROOT):
        if kept.exists():
            shutil.rmtree(kept)
        shutil.copytree(run_dir, kept, ignore=shutil.ignore_patterns("checkpoint*"))
        run_dir = kept
    write_seed_results(cell, run_dir, saved, summary, summary["command"],
                       summary.get("git_revision", "unknown (imported run)"))
    return [s["seed"] for s in summary["seeds"]]


def _write_base(cell: Cell, res: dict, episodes: int, meta: dict) -> None:
    """A base-controller cell's one result file (evaluation seed 0) from an evaluate() summary."""
    _write(cell.result(0), {
        "experiment": cell.experiment, "task": cell.task, "method": cell.method, "seed": 0,
        **meta, "wall_s": res["wall_s"], **({"pad_gap": cell.pad_gap} if cell.pad_gap else {}),
        "test": {"test_success": res["success_rate"], "train_success": res["success_rate"],
                 "test_mean_steps": res["mean_steps"],
                 "test_misbehaviour": res["misbehaviour_rate"], "episodes": episodes}})


def run_base(cell: Cell, episodes: int = 1000) -> None:
    """Evaluates a base controller (a cell of one 'seed': the evaluation seed 0)."""
    from ddpgwb_jax.evaluate import EvaluateConfig, evaluate_controllers

    cfg = EvaluateConfig(task=cell.task, policy=cell.controller, episodes=episodes, seed=0,
                         episode_length=cell.episode_length, ensemble_length=cell.episode_length,
                         pad_gap=cell.pad_gap)
    res = evaluate_controllers(cell.task, [cell.controller], cfg)[cell.controller]
    command = (f"python -m ddpgwb_jax.evaluate task={cell.task} policy={cell.controller} "
               f"episodes={episodes} seed=0 episode_length={cell.episode_length} "
               f"ensemble_length={cell.episode_length}"
               + (f" pad_gap={cell.pad_gap}" if cell.pad_gap else ""))
    from ddpgwb_jax import provenance

    _write_base(cell, res, episodes, provenance.stamp(command))


def import_evaluation(cell: Cell, path: Path, episodes: int = 1000) -> None:
    """Adopts an evaluate-CLI result file (`out=`) into a base-controller cell.

    Raises ValueError when the file lacks the cell's task / controller, or was made with another
    episode count or step limit.
    """
    doc = json.loads(Path(path).read_text())
    res = doc.get("tasks", {}).get(cell.task, {}).get(cell.controller)
    if res is None:
        raise ValueError(f"{path} holds no {cell.task} / {cell.controller} result")
    if res["episodes"] != episodes or res["episode_length"] != cell.episode_length:
        raise ValueError(f"{path}: {res['episodes']} episodes of {res['episode_length']} steps, "
                         f"the cell needs {episodes} of {cell.episode_length}")
    if doc.get("pad_gap", 0.0) != cell.pad_gap:
        raise ValueError(f"{path}: pad_gap {doc.get('pad_gap', 0.0)}, the cell needs "
                         f"{cell.pad_gap}")
    if doc.get("ls_iterations", 0):
        raise ValueError(f"{path}: ls_iterations {doc['ls_iterations']}, the cells use the "
                         "scene's (0)")
    _write_base(cell, res, episodes, {
        "card": doc["card"], "date": doc["date"], "command": doc["command"],
        "git_revision": doc.get("git_revision", "unknown (imported evaluation)")})


def cells_of(names: list[str], tasks) -> list[Cell]:
    unknown = [n for n in names if n not in EXPERIMENTS and n != "all"]
    if unknown:
        raise ValueError(f"unknown experiment {unknown[0]!r}; valid: {', '.join(EXPERIMENTS)}, all")
    names = list(EXPERIMENTS) if "all" in names else names
    seen, out = set(), []
    for n in names:
        for c in EXPERIMENTS[n](tasks):
            if c not in seen:
                seen.add(c)
                out.append(c)
    return out


# a training run given less time than this is not started (compiling alone takes longer)
MIN_RUN_S = 60.0


def run_cells(cells: list[Cell], max_runs: int = 0, extra: tuple[str, ...] = (),
              progress: bool = True, base_episodes: int = 1000, time_limit: float = 0.0,
              seeds_per_run: int = 0, only: tuple[int, ...] = (), **kw) -> int:
    """Runs the missing seeds of each cell; returns the number of runs made (stopped ones too).

    With `time_limit` (seconds from this call) every training run gets the time left as its
    `stop_after_s`, so it stops with a checkpoint that the next call resumes, and no run starts
    with less than MIN_RUN_S left. `seeds_per_run` > 0 caps the seeds vmapped in one run, so
    that a cell too slow for one call accumulates a few seeds at a time. `only` (when given)
    restricts each cell to those seeds, so that processes on separate cores or machines can
    fill in different seeds of one cell at once.
    """
    runs, start = 0, time.monotonic()
    for cell in cells:
        todo = [s for s in cell.missing() if not only or s in only]
        for first, count in _groups(todo, seeds_per_run):
            if max_runs and runs >= max_runs:
                return runs
            limit = ()
            if time_limit and not cell.controller:
                left = time_limit - (time.monotonic() - start)
                if left < MIN_RUN_S:
                    print(f"time limit: {left:.0f} s left, no further runs started", flush=True)
                    return runs
                limit = (f"stop_after_s={max(left, 1e-3):.3f}",)  # 0 would mean no limit
            print(f"== {cell.experiment}/{cell.task}/{cell.method}: "
                  f"seeds {first}..{first + count - 1}", flush=True)
            if cell.controller:
                run_base(cell, base_episodes)
            else:
                run_training(cell, first, count, (*extra, *limit), progress, **kw)
            runs += 1
    return runs


def _import_cli(cells: list[Cell], path: Path, extra: tuple[str, ...] = ()) -> int:
    """--import-run: adopts an evaluate result file or a finished run into the selected cell.

    An evaluate result file goes into a base cell, a run directory into a training cell; exactly
    one such cell must be selected.
    """
    import sys

    evaluation = path.is_file()
    kind = "base-controller" if evaluation else "training"
    chosen = [c for c in cells if bool(c.controller) == evaluation]
    try:
        if len(chosen) != 1:
            raise ValueError(f"--import-run of {path} needs exactly one {kind} cell selected "
                             f"(--tasks, --methods), got {len(chosen)}")
        c = chosen[0]
        what = import_evaluation(c, path) if evaluation else import_run(c, path, extra)
    except (ValueError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"imported {path}{'' if evaluation else f' (seeds {what})'} into "
          f"{c.experiment}/{c.task}/{c.method}")
    return 0


def _seed_list(text: str) -> tuple[int, ...]:
    """--seeds: "3,4" -> (3, 4); "" -> () (every seed). Raises ValueError naming what is valid."""
    if not text:
        return ()
    valid = [str(s) for s in range(SEEDS)]
    if any(s not in valid for s in text.split(",")):
        raise ValueError(f"--seeds takes comma-separated seeds in 0..{SEEDS - 1}, got {text!r}")
    return tuple(int(s) for s in text.split(","))


def main(default: str, argv: list[str] | None = None) -> int:
    """CLI shared by the experiment scripts (`default`: the script's experiment)."""
    import argparse
    import sys

    p = argparse.ArgumentParser(description=f"Run the missing cells of {default} (resumable).")
    p.add_argument("experiments", nargs="*", default=[default],
                   help=f"experiment names or all; valid: {', '.join(EXPERIMENTS)}")
    p.add_argument("--tasks", default=",".join(TASKS))
    p.add_argument("--methods", default="", help="only these methods (comma-separated), in order")
    p.add_argument("--missing", action="store_true", help="list the missing cells and stop")
    p.add_argument("--max-runs", type=int, default=0, help="stop after this many runs (0: all)")
    p.add_argument("--seeds-per-run", type=int, default=0, metavar="N",
                   help="train at most N seeds of a cell in one run (0: all its missing seeds); "
                        "pass the same N to resume an interrupted run")
    p.add_argument("--seeds", default="", metavar="LIST",
                   help="only these seeds of each cell (comma-separated, e.g. 3,4); the others "
                        "are left to other calls")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="extra training overrides for every run (e.g. preset=quick)")
    p.add_argument("--time-limit", type=float, default=0.0, metavar="SECONDS",
                   help="stop training runs with a checkpoint so that this command ends within "
                        "about SECONDS (the next call resumes them; a run's final test is not "
                        "split, so leave room for it)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--work-dir", default="", metavar="DIR",
                   help="run (and resume) training runs under DIR instead of the results tree; "
                        "finished runs are copied into their cells without their checkpoints")
    p.add_argument("--import-run", metavar="RUN_DIR", default="",
                   help="adopt a finished training run (a run directory) or an evaluate "
                        "result file (base controllers) into the one selected cell, then stop")
    args = p.parse_args(argv)
    tasks = args.tasks.split(",")
    bad = [t for t in tasks if t not in TASKS]
    try:
        if bad:
            raise ValueError(f"unknown task {bad[0]!r}; valid tasks: {', '.join(TASKS)}")
        if args.seeds_per_run < 0:
            raise ValueError(f"--seeds-per-run must be >= 0, got {args.seeds_per_run}")
        if args.time_limit < 0:
            raise ValueError(f"--time-limit must be >= 0 seconds, got {args.time_limit:g}")
        only = _seed_list(args.seeds)
        cells = cells_of(args.experiments, tasks)
        if args.methods:
            order = args.methods.split(",")
            cells = sorted((c for c in cells if c.method in order),
                           key=lambda c: order.index(c.method))
            if not cells:
                raise ValueError(f"no cell has method {args.methods!r}")
        if args.set:
            from ddpgwb_jax.config import resolve_run

            resolve_run(list(args.set))  # a bad override fails here, before any run
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.import_run:
        return _import_cli(cells, Path(args.import_run), tuple(args.set))
    work = Path(args.work_dir) if args.work_dir else None
    if args.missing:
        todo = [(c, c.missing()) for c in cells if c.missing()]
        for c, seeds in todo:
            runs = []
            # base cells have no run dirs: none found
            for first, count in _groups(seeds, args.seeds_per_run):
                done = resumable_from(live_run_dir(c, first, count, work))
                if done:
                    runs.append(f"seeds {first}..{first + count - 1} resumable after "
                                f"evaluation {done}")
            print(f"{c.experiment}/{c.task}/{c.method}: seeds {seeds}"
                  + (f" ({'; '.join(runs)})" if runs else ""))
        print(f"{sum(len(s) for _, s in todo)} seed results missing in {len(todo)} of "
              f"{len(cells)} cells")
        return 0
    from ddpgwb_jax import _xla

    _xla.configure()
    n = run_cells(cells, args.max_runs, tuple(args.set), not args.no_progress,
                  time_limit=args.time_limit, seeds_per_run=args.seeds_per_run, only=only,
                  work_dir=work)
    left = sum(len(c.missing()) for c in cells)
    print(f"{n} runs made; {left} seed results still missing")
    return 0
