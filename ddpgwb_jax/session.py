"""How one session runs a training run: the settings that do not change what it computes.

Where its files go, what it shows, when it checkpoints and stops, on which devices. They are
given on the command line as flat `key=value` arguments beside the run's own settings
(`config.resolve_run` splits the two); `config.json` never holds them, so a resumed run may set
them anew (`for_session`). No jax imports.
"""

import dataclasses

from ddpgwb_jax.cli import apply_overrides


@dataclasses.dataclass(frozen=True)
class Session:
    """How one session runs a run; none of it changes what the run computes."""

    run_dir: str = ""  # where results go; default runs/<task>-<algo>-<time>
    resume: str = ""  # a run directory to continue
    progress: bool = True  # print a progress bar
    # evaluations between checkpoints (and always at the end); 0: none, the run cannot be
    # resumed, and one stopped by stop_after / stop_after_s ends with its final test
    checkpoint_every: int = 10
    stop_after: int = 0  # stop (checkpointed) after this many evaluations; 0: run to the end
    # stop (checkpointed) before this many seconds of this session (compiling included): at
    # the first period after which two more and a checkpoint might not fit (the final test is
    # not split); 0: no limit
    stop_after_s: float = 0.0
    devices: str = "all"  # local devices to shard the seeds over: "all" or a count


SESSION_KEYS = tuple(f.name for f in dataclasses.fields(Session))
DEFAULT_SESSION = Session()


def validate_session(session: Session) -> Session:
    """Checks a session's settings; raises ValueError (one line) on a bad value."""
    if session.devices != "all" and not (session.devices.isdigit() and int(session.devices) > 0):
        raise ValueError(f"devices must be 'all' or a positive count, got {session.devices!r}")
    if session.checkpoint_every < 0:
        raise ValueError(f"checkpoint_every must be >= 0 (0: no checkpoints), got "
                         f"{session.checkpoint_every}")
    if session.stop_after < 0 or session.stop_after_s < 0:
        raise ValueError("stop_after and stop_after_s must be >= 0")
    return session


def session_overrides(argv: list[str]) -> list[str]:
    """The arguments among argv that set a SESSION_KEYS setting."""
    return [a for a in argv if a.partition("=")[0] in SESSION_KEYS]


def for_session(argv: list[str]) -> Session:
    """The settings of a session that resumes a run (whose config is its saved one).

    It runs to the end (stop_after and stop_after_s 0) unless argv sets this session's own
    stop; progress, checkpoint_every and devices may change too.

    Raises:
      ValueError: argv sets a run setting, or a bad session value.
    """
    others = [a for a in argv if a not in session_overrides(argv)
              or a.partition("=")[0] in ("run_dir", "resume")]
    if others:
        free = [k for k in SESSION_KEYS if k not in ("run_dir", "resume")]
        raise ValueError(f"resume= continues a run with its saved config (only "
                         f"{'=, '.join(free)}= may change); drop {others[0]!r}")
    return validate_session(apply_overrides(Session(), argv))
