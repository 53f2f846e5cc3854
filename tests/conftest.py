"""Test configuration: CPU only, XLA fast math (see ddpgwb_jax/_xla.py), shared fixtures."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

from ddpgwb_jax import _xla  # noqa: E402  (must run before jax is imported)

_xla.configure()

import jax  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def key() -> jax.Array:
    return jax.random.key(0)
