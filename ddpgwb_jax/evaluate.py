"""Evaluate a policy on a task, on device, and print a table.

  python -m ddpgwb_jax.evaluate task=cup_cup policy=base1 episodes=1000 seed=0
  python -m ddpgwb_jax.evaluate task=all policy=all episodes=1000 out=results/base_controllers.json

`task` and `policy` take a name or `all`; policies are the base controllers (default, base0,
base1) or a finished training run's directory (its best actor; `policy_seed=` picks the seed).
With `out=` the figures are written as JSON with the card, date and command; with
`video=clip.gif` (or .mp4) `video_episodes` episodes are rendered, both views side by side:

  python -m ddpgwb_jax.evaluate task=stacking policy=default episodes=10 video=docs/base.gif
  python -m ddpgwb_jax.evaluate policy=results/runs/ddpgwb_stacking episodes=100 \
      video=docs/ddpgwb.gif
"""

from ddpgwb_jax import _xla

_xla.configure()

import dataclasses  # noqa: E402
import json  # noqa: E402
import shlex  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from ddpgwb_jax import provenance  # noqa: E402
from ddpgwb_jax import tasks as task_registry  # noqa: E402
from ddpgwb_jax.cli import HELP_WORDS, guarded, parse_overrides  # noqa: E402
from ddpgwb_jax.names import CONTROLLER_VARIANTS as VARIANTS  # noqa: E402
from ddpgwb_jax.names import POLICY_FILE, RUN_PHYSICS, check_run_physics  # noqa: E402


@dataclasses.dataclass(frozen=True)
class EvaluateConfig:
    """Settings of an evaluation run."""

    task: str = "stacking"  # a task name, or "all"
    policy: str = "default"  # a base controller (default, base0, base1), or "all"
    episodes: int = 1000  # episodes per (task, policy)
    seed: int = 0  # PRNG seed of the initial states
    episode_length: int = 100  # step limit of the default controller's episodes
    ensemble_length: int = 140  # step limit of base0 / base1 (the paper's ensemble experiment)
    out: str = ""  # JSON file to write; empty: print only
    chunk: int = 0  # episodes per compiled call (0: all at once); results are concatenated
    policy_seed: int = 0  # a trained run's seed (0-based within its sweep)
    video: str = ""  # .gif or .mp4 file to render episodes into; empty: no video
    video_episodes: int = 2  # episodes in the video
    pad_gap: float = 0.0  # base controllers: m between the closed pads (a run: its own)
    ls_iterations: int = 0  # base controllers: solver line-search iterations (a run: its own)


def parse_args(argv: list[str]) -> EvaluateConfig:
    """Parses `key=value` arguments; raises ValueError with the valid choices."""
    cfg = parse_overrides(EvaluateConfig, argv)
    if cfg.task != "all" and cfg.task not in task_registry.TASKS:
        raise ValueError(f"unknown task {cfg.task!r}; valid tasks: "
                         f"{', '.join(task_registry.names())}, all")
    if cfg.policy != "all" and cfg.policy not in VARIANTS:
        if not Path(cfg.policy, "config.json").is_file():
            raise ValueError(f"unknown policy {cfg.policy!r}; valid policies: "
                             f"{', '.join(VARIANTS)}, all, or a training run's directory")
        if not Path(cfg.policy, POLICY_FILE).is_file():
            raise ValueError(f"{cfg.policy} holds no {POLICY_FILE}: the run has not finished")
        run_cfg = json.loads(Path(cfg.policy, "config.json").read_text())
        if any(a.startswith("task=") for a in argv) and cfg.task != run_cfg["task"]:
            raise ValueError(f"the run in {cfg.policy} trained on {run_cfg['task']}, "
                             f"not {cfg.task}")
        physics = {k: run_cfg.get(k, default) for k, default in RUN_PHYSICS.items()}
        for k, v in physics.items():
            if any(a.startswith(f"{k}=") for a in argv) and getattr(cfg, k) != v:
                raise ValueError(f"the run in {cfg.policy} trained with {k}={v}, "
                                 f"not {getattr(cfg, k)}")
        cfg = dataclasses.replace(cfg, task=run_cfg["task"], **physics)
    if cfg.video:
        from ddpgwb_jax.video import check_path

        check_path(cfg.video)
        if "all" in (cfg.task, cfg.policy) or cfg.video_episodes < 1:
            raise ValueError("a video needs one task, one policy and video_episodes >= 1")
    check_run_physics(cfg)
    if min(cfg.episodes, cfg.episode_length, cfg.ensemble_length) < 1:
        raise ValueError("episodes, episode_length and ensemble_length must be positive")
    if cfg.chunk < 0 or (cfg.chunk and cfg.episodes % cfg.chunk):
        raise ValueError(f"chunk must divide episodes ({cfg.episodes}), got {cfg.chunk}")
    if cfg.out and not Path(cfg.out).parent.is_dir():
        raise ValueError(f"output folder does not exist: {Path(cfg.out).parent}")
    return cfg


def _chunked(fn, cfg: EvaluateConfig, limit: int, *args) -> dict:
    """Runs `fn(*args, key)` over cfg.episodes in chunks (one compile) -> summary with timing."""
    import jax

    from ddpgwb_jax.evaluation import summarize

    t0 = time.perf_counter()
    key = jax.random.key(cfg.seed)
    parts = [fn(*args, jax.random.fold_in(key, i))
             for i in range(cfg.episodes // (cfg.chunk or cfg.episodes))]
    metrics = jax.block_until_ready(jax.tree.map(lambda *x: jax.numpy.concatenate(x), *parts))
    return {**summarize(metrics), "episode_length": limit,
            "wall_s": round(time.perf_counter() - t0, 2)}


def evaluate_controllers(task: str, variants, cfg: EvaluateConfig) -> dict:
    """Evaluates base-controller variants of one task with a single compiled program."""
    import jax

    from ddpgwb_jax.controllers import CONTROLLERS, controller_law
    from ddpgwb_jax.envs import EnvConfig, make_env
    from ddpgwb_jax.evaluation import evaluate

    horizon = max(cfg.episode_length, cfg.ensemble_length)
    env = make_env(task, EnvConfig.of_run(cfg, horizon))
    chunk = cfg.chunk or cfg.episodes
    compiled = {}  # per control law: numbers and limit are traced, so its variants share one

    def runner(law):
        def run(params, limit, key):
            policy = lambda obs: law(obs, params)  # noqa: E731
            return evaluate(policy, env, key, chunk, step_limit=limit)

        return compiled.setdefault(law, jax.jit(run))

    out = {}
    for v in variants:
        limit = cfg.ensemble_length if v in ("base0", "base1") else cfg.episode_length
        params = CONTROLLERS[task][v]
        out[v] = _chunked(runner(controller_law(params)), cfg, limit, params, limit)
    return out


def make_policy(task: str, policy: str, cfg: EvaluateConfig):
    """(env, policy fn, image size or None) for a base controller or a trained run.

    The image size is set for image policies: they take `(obs, frames)` rendered at that size.
    """
    from ddpgwb_jax.controllers import make_controller
    from ddpgwb_jax.envs import EnvConfig, make_env

    if policy in VARIANTS:
        limit = cfg.ensemble_length if policy in ("base0", "base1") else cfg.episode_length
        env = make_env(task, EnvConfig.of_run(cfg, limit))
        return env, make_controller(task, policy), None
    from ddpgwb_jax.policies import load_policy

    trained = load_policy(policy, cfg.policy_seed)
    env = make_env(task, EnvConfig.of_run(trained.cfg, trained.cfg.episode_length))
    return env, trained.act, trained.cfg.image_size if trained.image else None


def evaluate_trained(task: str, cfg: EvaluateConfig) -> dict:
    """Evaluates a trained run's best actor (one seed) on its task."""
    import jax

    from ddpgwb_jax.evaluation import evaluate
    from ddpgwb_jax.render import make_renderer, pose_renderers

    env, policy, size = make_policy(task, cfg.policy, cfg)
    render = None  # image policies see the frames their training rendered (of each qpos)
    if size is not None:
        render, _ = pose_renderers(make_renderer(env.mj_model, height=size, width=size),
                                   env.mjx_model)
    chunk = cfg.chunk or cfg.episodes
    fn = jax.jit(lambda key: evaluate(policy, env, key, chunk, render=render))
    name = f"{Path(cfg.policy).name}/seed{cfg.policy_seed}"
    return {name: _chunked(fn, cfg, env.config.episode_length)}


def write_video(cfg: EvaluateConfig) -> None:
    """Renders `video_episodes` episodes of the policy into cfg.video."""
    import jax
    import numpy as np

    from ddpgwb_jax import video
    from ddpgwb_jax.render import make_renderer, pose_renderers

    env, policy, size = make_policy(cfg.task, cfg.policy, cfg)
    image = size is not None
    render, _ = pose_renderers(make_renderer(env.mj_model, height=size or 128, width=size or 128),
                               env.mjx_model)
    frames, length = jax.jit(lambda k: video.record(policy, env, k, cfg.video_episodes, render,
                                                    image))(jax.random.key(cfg.seed))
    video.write(cfg.video, video.to_clip(np.asarray(frames), np.asarray(length)))
    print(f"wrote {cfg.video} ({cfg.video_episodes} episodes, {int(length.sum())} steps)")


def _main(argv: list[str]) -> int:
    if any(a in HELP_WORDS for a in argv):
        print((__doc__ or "").strip())
        return 0
    cfg = parse_args(argv)
    from ddpgwb_jax.distributed import card

    tasks = list(task_registry.names()) if cfg.task == "all" else [cfg.task]
    trained = cfg.policy not in (*VARIANTS, "all")  # a run directory
    if trained:  # the run's files and policy_seed, before the table's first line
        from ddpgwb_jax.policies import run_config

        run_config(cfg.policy, cfg.policy_seed)
    if cfg.out:
        _writable_file(Path(cfg.out))
    variants = list(VARIANTS) if cfg.policy == "all" else [cfg.policy]
    print(f"{cfg.episodes} episodes each on {card()}")
    print("| task | policy | step limit | success | mean steps (successes) | misbehaviour "
          "| wall s |")
    print("|---|---|---|---|---|---|---|")
    results = {}
    for task in tasks:
        if trained:
            results[task] = evaluate_trained(task, cfg)
        else:
            results[task] = evaluate_controllers(task, variants, cfg)
        for v, r in results[task].items():
            print(f"| {task} | {v} | {r['episode_length']} | {r['success_rate']:.2%} | "
                  f"{r['mean_steps']:.1f} | {r['misbehaviour_rate']:.2%} | {r['wall_s']} |",
                  flush=True)
    if cfg.out:
        doc = {**provenance.stamp("python -m ddpgwb_jax.evaluate " + shlex.join(argv)),
               **{k: getattr(cfg, k) for k in RUN_PHYSICS}, "tasks": results}
        Path(cfg.out).write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {cfg.out}")
    if cfg.video:
        write_video(cfg)
    return 0


def _writable_file(path: Path) -> None:
    if path.is_dir():
        raise IsADirectoryError(f"out={path} is a directory, not a file")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"parent folder of out does not exist: {path.parent}")


main = guarded(_main, "evaluate")


if __name__ == "__main__":
    sys.exit(main())
