"""Actor and critic of the paper (SPEC §3): 2 x 256 ReLU MLPs; tanh actor, sigmoid critic.

The critic ends in a sigmoid because with a 0/1 success reward every return lies in [0, 1].
"""

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


class Actor(nn.Module):
    """mu(s): obs [..., obs_dim] -> action [..., act_dim] in (-1, 1).

    `zero_output`: the output layer starts at zero, so mu(s) = 0 everywhere at initialisation
    (Residual RL: the first policy is the base controller itself).
    """

    act_dim: int = 5
    hidden: Sequence[int] = (256, 256)
    zero_output: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        """obs [..., obs_dim] -> action [..., act_dim] in [-1, 1]."""
        x = obs
        for h in self.hidden:
            x = nn.relu(nn.Dense(h)(x))
        init = nn.initializers.zeros if self.zero_output else nn.linear.default_kernel_init
        return jnp.tanh(nn.Dense(self.act_dim, kernel_init=init)(x))


class Critic(nn.Module):
    """Q(s, a): obs [..., obs_dim], action [..., act_dim] -> [...] in (0, 1)."""

    hidden: Sequence[int] = (256, 256)

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        """Q values [...] in (0, 1)."""
        x = jnp.concatenate([obs, action], axis=-1)
        for h in self.hidden:
            x = nn.relu(nn.Dense(h)(x))
        return nn.sigmoid(nn.Dense(1)(x))[..., 0]


def spatial_softmax(features: jax.Array) -> jax.Array:
    """Expected image coordinates of each channel's softmax over pixels (Levine et al. 2016).

    Args:
      features: [..., H, W, C] activations.

    Returns:
      [..., 2 * C] keypoints: (x, y) per channel, in [-1, 1] (x to the right, y down the image).
    """
    *lead, h, w, c = features.shape
    flat = features.reshape(*lead, h * w, c)
    attention = jax.nn.softmax(flat, axis=-2)  # over pixels, per channel
    ys, xs = jnp.meshgrid(jnp.linspace(-1.0, 1.0, h), jnp.linspace(-1.0, 1.0, w), indexing="ij")
    x = jnp.einsum("...pc,p->...c", attention, xs.reshape(-1))
    y = jnp.einsum("...pc,p->...c", attention, ys.reshape(-1))
    return jnp.concatenate([x, y], axis=-1)


class ImageActor(nn.Module):
    """mu(images, proprio) (SPEC §3): one CNN shared by all views, spatial-softmax keypoints.

    Each view goes through 3 conv layers (3x3, stride 1, `channels` filters, ReLU), then a
    channel-wise spatial softmax gives 2 * channels keypoint coordinates; the views' keypoints and
    the proprioception feed the same MLP as the state actor.

    `dtype` is the convolutions' compute dtype (their parameters stay float32); bfloat16 halves
    the memory traffic of the activations, which sets the CNN's speed on a GPU. The keypoints and
    the MLP are always float32.
    """

    act_dim: int = 5
    hidden: Sequence[int] = (256, 256)
    channels: int = 8
    proprio_dim: int = 8  # leading entries of the state observation: hand pose, opening, force
    dtype: str = "float32"  # compute dtype of the convolutions: float32 or bfloat16

    @nn.compact
    def __call__(self, frames: jax.Array, obs: jax.Array) -> jax.Array:
        """frames: uint8 [..., V, H, W, 3]; obs: [..., obs_dim] (its proprioception is used)."""
        *lead, v, h, w, _ = frames.shape
        dtype = jnp.dtype(self.dtype)
        x = frames.reshape(-1, h, w, 3).astype(dtype) / jnp.asarray(255, dtype)
        for _ in range(3):
            x = nn.relu(nn.Conv(self.channels, (3, 3), strides=1, padding="VALID", dtype=dtype)(x))
        keypoints = spatial_softmax(x.astype(jnp.float32)).reshape(*lead, v * 2 * self.channels)
        x = jnp.concatenate([keypoints, obs[..., : self.proprio_dim]], axis=-1)
        for size in self.hidden:
            x = nn.relu(nn.Dense(size)(x))
        return jnp.tanh(nn.Dense(self.act_dim)(x))
