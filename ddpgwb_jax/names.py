"""Registered names, importable without jax or MuJoCo (CLIs validate arguments before any work)."""

TASK_NAMES = ("stacking", "block_cup", "cup_cup")
CONTROLLER_VARIANTS = ("default", "base0", "base1")

POLICY_FILE = "policy.msgpack"  # a finished run's best actors, next to its config.json
