"""Training configuration: frozen dataclasses, named presets, validation (no jax imports).

Two kinds of settings: `TrainConfig` says what a run computes (saved in its `config.json` and
fixed for its life); `Session` says how one session runs it (where its files go, progress,
checkpoints, when to stop, which devices), none of which changes its results, so a resumed run
may set it anew. Both take flat `key=value` arguments on the command line. `resolve_run(argv)`
applies `preset=` first, then every other override, then checks the result; any problem is a
ValueError whose message is one line naming what is valid. `resolve(argv)` is the same for
argv without session settings.
"""

import dataclasses
import math

from ddpgwb_jax import tasks
from ddpgwb_jax.agent import registry
from ddpgwb_jax.cli import apply_overrides, check_keys, field_names
from ddpgwb_jax.names import CONTROLLER_VARIANTS, CONV_IMPLS, check_run_physics
from ddpgwb_jax.session import (  # noqa: F401  (re-exported: a run's settings in one place)
    DEFAULT_SESSION,
    SESSION_KEYS,
    Session,
    for_session,
    session_overrides,
    validate_session,
)

OBS_KINDS = ("state", "image")
OVERLAP = ("auto", "on", "off")
COMPUTE_DTYPES = ("float32", "bfloat16")
PRESETS = ("fast", "wide", "paper", "quick")


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """Learner settings; defaults are the paper's (SPEC §3) except the network inputs."""

    actor_lr: float = 1e-3  # Adam learning rate of the actor
    critic_lr: float = 1e-3  # Adam learning rate of the critic
    gamma: float = 0.99  # discount
    tau: float = 5e-3  # Polyak step of the target networks
    batch_size: int = 256  # transitions per gradient step
    buffer_size: int = 1_000_000  # replay capacity per seed (never more than total_steps is kept)
    hidden: int = 256  # width of both hidden layers of actor and critic
    noise_std: float = 0.1  # Gaussian exploration noise added to every executed action
    bc_lambda: float = 0.02  # lambda: weight of Q in the actor loss (Eq. 4 / 8)
    epsilon_start: float = 1.0  # probability of executing a base action at step 0
    epsilon_decay: float = 2e-5  # drop of epsilon per env step (delta)
    controllers: tuple = ("default",)  # base controllers of the ensemble (default, base0, base1)
    mixed_q: bool = True  # act by argmax Q over {mu(s)} and the base actions (Eq. 1 / 5)
    base_bootstrap: bool = True  # max over base actions in the critic target (Eq. 3 / 7)
    bc_filter: bool = True  # Q-filtered behaviour cloning in the actor loss (Eq. 4 / 8)
    target_actor: bool = True  # use the target actor in the critic target (else the online one)
    # Critic burn-in: env steps per seed before the actor's first update (the critic learns
    # alone until then; for Residual RL the executed policy stays the base controller)
    actor_delay: int = 0
    residual_scale: float = 1.0  # Residual RL: the executed action is base + scale * residual
    # Residual RL: weight of the mean squared residual against the mean Q in the actor loss
    # (the action_l2 penalty of the DDPG + HER that residual policy learning was built on)
    residual_l2: float = 1.0
    # Network inputs (not in the paper, which feeds the raw 20-D state; false/false gives that):
    obs_norm: bool = True  # scale the state inputs by the env's fixed centre and spread
    rel_features: bool = True  # also feed the env's hand-to-object, object-to-target offsets
    image_dtype: str = "float32"  # obs=image: compute dtype of the CNN (float32 or bfloat16)
    # obs=image: how the CNN's convolutions are computed, the same function either way: xla
    # (XLA's convolution), taps (shifted slices times kernel rows, fused by XLA), taps_dk_conv
    # (taps, with XLA's convolution for the kernel gradient), pallas / pallas_dot (Pallas
    # kernels on the CUDA cores / as matrix products on the tensor cores), s2d / s2d4 (XLA's
    # convolution of 2x2 / 4x4 pixel blocks as channels: a 2x2 kernel, 4x / 16x the channels)
    conv_impl: str = "xla"
    # compute dtype of the state actor's and the critic's hidden layers (float32 or bfloat16;
    # parameters, output layers and losses stay float32)
    net_dtype: str = "float32"
    # Adam over each network's parameters raveled into one vector (optax.flatten): the same
    # elementwise arithmetic on one array per network instead of one per weight and bias
    flat_opt: bool = False


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run of one algorithm on one task, over `seeds` independent seeds."""

    task: str = "stacking"  # stacking, block_cup or cup_cup
    algo: str = "ddpgwb"  # ddpgwb, ddpgfd (DDPG w/ BC + Demo), residual (Residual RL) or her
    preset: str = "fast"  # fast (30 envs per seed), wide (200, GPU), paper (one env), quick (CPU)
    seeds: int = 1  # independent seeds, vmapped in one program; seed i uses seed + i
    seed: int = 0  # first seed
    total_steps: int = 200_000  # env steps per seed (rounded up to whole evaluation periods)
    num_envs: int = 30  # envs per seed stepped in parallel (30 x 4 x 25 = one period of 3000)
    collect_steps: int = 4  # steps of every env between two update phases
    update_ratio: float = 1.0  # gradient steps per env step (the paper's schedule gives ~1)
    warmup_ramp: bool = True  # at most 5 |buffer| / batch_size updates per phase (reference code)
    episode_length: int = 100  # steps before truncation
    eval_every: int = 3000  # env steps per seed between evaluations (30 episodes of 100 steps)
    eval_episodes: int = 100  # noise-free test episodes per evaluation
    test_episodes: int = 1000  # episodes of the final test of the best parameters
    # Step the evaluation episodes of a period's actor in one batch with the next period's
    # training envs (same outcomes, fewer sequential steps); auto: on GPU/TPU, off on the CPU.
    eval_overlap: str = "auto"  # auto, on or off (obs=image always evaluates on its own)
    demo_episodes: int = 500  # ddpgfd: successful base-controller episodes in the demo buffer
    demo_attempts: int = 2000  # ddpgfd: base-controller episodes run (at once) to find them
    demo_batch: int = 128  # ddpgfd: demo rows appended to the agent's batch_size rows (SPEC §4)
    obs: str = "state"  # what the actor sees: state (20-D) or image (two views + proprio)
    image_size: int = 128  # obs=image: height and width of each view in pixels
    pad_gap: float = 0.0  # m between the closed finger pads (0: touching, the scene; at most 0.04)
    ls_iterations: int = 0  # solver line-search iterations (0: the scene's; cups 30, faster at 6)
    agent: AgentConfig = AgentConfig()

    # Derived sizes: read-only, never written back.
    @property
    def steps_per_iter(self) -> int:
        """Env steps per collect phase, over all of a seed's envs."""
        return self.num_envs * self.collect_steps

    @property
    def updates_per_iter(self) -> int:
        """Gradient updates per update phase (update_ratio per env step, at least one)."""
        return max(1, round(self.update_ratio * self.steps_per_iter))

    @property
    def iters_per_eval(self) -> int:
        """Collect-and-update phases per evaluation period."""
        return max(1, round(self.eval_every / self.steps_per_iter))

    @property
    def steps_per_eval(self) -> int:
        """Env steps per evaluation period (eval_every rounded to whole phases)."""
        return self.iters_per_eval * self.steps_per_iter

    @property
    def num_evals(self) -> int:
        """Evaluation periods in the run: enough to cover total_steps."""
        return max(1, math.ceil(self.total_steps / self.steps_per_eval))

    @property
    def buffer_capacity(self) -> int:
        """Replay slots per seed: buffer_size, or fewer when the run stores fewer steps."""
        return min(self.agent.buffer_size, self.num_evals * self.steps_per_eval)


_PRESETS = {
    "fast": {},
    # A GPU's preset: 200 envs per seed, stepped once before each phase of 200 updates (the same
    # update-to-data ratio and 3,000-step periods); on an H100, in one 5-seed stacking run each,
    # it tested 1.3 points above `fast` in half the training time
    # (results/runs/ddpgwb_stacking_ne200/).
    # A CPU stalls on batches this wide.
    "wide": {"num_envs": 200, "collect_steps": 1},
    # SPEC §3: one env; after every 100 steps (one episode's worth) as many gradient steps.
    "paper": {"num_envs": 1, "collect_steps": 100},
    # About 2 minutes on a 2-core CPU, compiling included: long enough for the actor to start
    # succeeding on stacking (14.1% test success of 64 episodes, seeds 1-3 43.8 / 28.1 / 17.2%,
    # 2026-12-24: results/runs/quick_stacking_cpu/).
    "quick": {"total_steps": 9600, "num_envs": 16, "collect_steps": 4, "eval_every": 1600,
              "eval_episodes": 16, "test_episodes": 64, "checkpoint_every": 2},
}


def validate(cfg: TrainConfig) -> TrainConfig:
    """Checks a config; raises ValueError (one line naming the valid choices) on a bad value."""
    tasks.check(cfg.task)
    registry.check(cfg.algo)
    if cfg.preset not in PRESETS:
        raise ValueError(f"unknown preset {cfg.preset!r}; valid presets: {', '.join(PRESETS)}")
    bad = [c for c in cfg.agent.controllers if c not in CONTROLLER_VARIANTS]
    if bad:
        raise ValueError(f"unknown controller {bad[0]!r}; valid controllers: "
                         f"{', '.join(CONTROLLER_VARIANTS)}")
    positive = ["seeds", "total_steps", "num_envs", "collect_steps", "episode_length", "eval_every",
                "eval_episodes", "test_episodes", "demo_episodes",
                "demo_attempts", "demo_batch"]
    for name in positive:
        if getattr(cfg, name) < 1:
            raise ValueError(f"{name} must be a positive integer, got {getattr(cfg, name)}")
    if cfg.test_episodes % cfg.eval_episodes:
        raise ValueError(f"test_episodes ({cfg.test_episodes}) must be a multiple of eval_episodes "
                         f"({cfg.eval_episodes})")
    if cfg.obs not in OBS_KINDS:
        raise ValueError(f"unknown obs {cfg.obs!r}; valid obs: {', '.join(OBS_KINDS)}")
    if cfg.eval_overlap not in OVERLAP:
        raise ValueError(f"unknown eval_overlap {cfg.eval_overlap!r}; valid: {', '.join(OVERLAP)}")
    if cfg.obs == "image":
        registry.check_images(cfg.algo)
    for name, valid in (("net_dtype", COMPUTE_DTYPES), ("image_dtype", COMPUTE_DTYPES),
                        ("conv_impl", CONV_IMPLS)):
        if getattr(cfg.agent, name) not in valid:
            raise ValueError(f"unknown agent.{name} {getattr(cfg.agent, name)!r}; valid: "
                             f"{', '.join(valid)}")
    check_run_physics(cfg)
    if cfg.image_size < 8:
        raise ValueError(f"image_size must be at least 8, got {cfg.image_size}")
    if cfg.update_ratio <= 0 or cfg.seed < 0:
        raise ValueError("update_ratio must be positive and seed >= 0")
    if cfg.agent.actor_delay < 0:
        raise ValueError(f"agent.actor_delay must be >= 0, got {cfg.agent.actor_delay}")
    if cfg.agent.residual_scale <= 0:
        raise ValueError(f"agent.residual_scale must be positive, got {cfg.agent.residual_scale}")
    if cfg.agent.residual_l2 < 0:
        raise ValueError(f"agent.residual_l2 must be >= 0, got {cfg.agent.residual_l2}")
    a = cfg.agent
    if a.batch_size < 1 or a.buffer_size < a.batch_size or a.hidden < 1:
        raise ValueError("agent.batch_size and agent.hidden must be positive and "
                         "agent.buffer_size at least agent.batch_size")
    if not (0 < a.tau <= 1 and 0 <= a.gamma <= 1 and 0 <= a.epsilon_start <= 1):
        raise ValueError("agent.tau must lie in (0, 1]; agent.gamma and agent.epsilon_start "
                         "in [0, 1]")
    return cfg


def resolve_run(argv: list[str]) -> tuple[TrainConfig, Session]:
    """Builds a run's config and this session's settings from command-line arguments.

    Args:
      argv: e.g. `["task=stacking", "seeds=5", "agent.bc_lambda=0.02", "progress=false"]`.

    Returns:
      (config, session), validated: the preset's values first, then the algorithm's defaults
      (`agent.registry.Entry.defaults`), then the overrides.

    Raises:
      ValueError: for an unknown key, a bad value or an invalid combination.
    """
    # one message naming every valid key, run and session settings alike
    check_keys(argv, field_names(TrainConfig()) + list(SESSION_KEYS))
    presets = [a for a in argv if a.startswith("preset=")]
    cfg = apply_overrides(TrainConfig(), presets)  # checks the value's type
    if cfg.preset not in PRESETS:
        raise ValueError(f"unknown preset {cfg.preset!r}; valid presets: {', '.join(PRESETS)}")
    preset = _PRESETS[cfg.preset]
    cfg = dataclasses.replace(cfg, **{k: v for k, v in preset.items() if k not in SESSION_KEYS})
    session = Session(**{k: v for k, v in preset.items() if k in SESSION_KEYS})
    rest = [a for a in argv if not a.startswith("preset=")]
    mine = session_overrides(rest)
    ours = [a for a in rest if a not in mine]
    asked = apply_overrides(cfg, ours)  # the algorithm's own defaults come next
    defaults = registry.check(asked.algo).defaults
    cfg = apply_overrides(cfg, [*(defaults(asked) if defaults else ()), *ours])
    return validate(cfg), validate_session(apply_overrides(session, mine))


def resolve(argv: list[str]) -> TrainConfig:
    """The run's config from arguments that hold no session setting (see `resolve_run`).

    Raises:
      ValueError: as `resolve_run`, and for a session setting (which `resolve_run` takes).
    """
    mine = session_overrides(argv)
    if mine:
        raise ValueError(f"{mine[0]!r} is a session setting, not part of the run's config; "
                         "resolve_run(argv) returns it with the config")
    return resolve_run(argv)[0]


def to_dict(cfg: TrainConfig) -> dict:
    """The config as plain JSON-able data (tuples become lists)."""
    return dataclasses.asdict(cfg)


# keys of older saved configs that no longer change anything (dropped when read back), and
# the session settings that older ones saved with the run's config
RETIRED = ("render_slots", *SESSION_KEYS)


def from_dict(data: dict) -> TrainConfig:
    """Inverse of `to_dict` (also of older saved configs, without their RETIRED keys)."""
    agent = AgentConfig(**{**data["agent"], "controllers": tuple(data["agent"]["controllers"])})
    kept = {k: v for k, v in data.items() if k not in RETIRED}
    return validate(TrainConfig(**{**kept, "agent": agent}))
