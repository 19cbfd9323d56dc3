"""Feature extractor for the :class:`~scate_gym.observations.BevEncoder` observation.

A small CNN on the ``bev`` image and an MLP on the ``vector``, concatenated. It is lighter than
SB3's ``NatureCNN`` (8x8 stride-4 first layer, 256 features) so that PPO updates on a CPU stay
short next to the env steps (about 3.5 M multiply-adds per 4 x 64 x 64 sample) and a saved policy
stays small (about 0.1 M parameters with the default heads).
"""

from __future__ import annotations

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

__all__ = ["BevExtractor"]


class BevExtractor(BaseFeaturesExtractor):
    """``{"bev": (B, C, H, W), "vector": (B, D)} -> (B, cnn_dim + vector_dim)`` features.

    ``bev`` arrives as float (SB3's ``preprocess_obs`` already divided the uint8 image by 255);
    four stride-2 convolutions (5x5, then 3x3; ``channels``) take a 64 x 64 grid to 4 x 4, then
    one linear layer gives ``cnn_dim`` features. ``vector`` goes through one linear layer of
    ``vector_dim`` units. ReLU throughout.

    Args:
        observation_space: the ``Dict`` space of :class:`~scate_gym.observations.BevEncoder`.
        cnn_dim: CNN output features.
        vector_dim: vector MLP output features.
        channels: output channels of the four convolutions.

    Raises:
        ValueError: the space lacks ``bev`` (3-D) or ``vector`` (1-D).
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        cnn_dim: int = 128,
        vector_dim: int = 64,
        channels: tuple[int, int, int, int] = (16, 32, 32, 32),
    ) -> None:
        bev = observation_space.spaces.get("bev")
        vec = observation_space.spaces.get("vector")
        if bev is None or vec is None or len(bev.shape) != 3 or len(vec.shape) != 1:
            raise ValueError(
                "BevExtractor needs a Dict space with 'bev' (C, H, W) and 'vector' (D,), got "
                f"{observation_space}"
            )
        super().__init__(observation_space, features_dim=cnn_dim + vector_dim)
        c1, c2, c3, c4 = channels
        self.cnn = nn.Sequential(
            nn.Conv2d(bev.shape[0], c1, kernel_size=5, stride=2, padding=2),
            nn.ReLU(),
            nn.Conv2d(c1, c2, kernel_size=3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(c2, c3, kernel_size=3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(c3, c4, kernel_size=3, stride=2, padding=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            n_flat = self.cnn(torch.zeros(1, *bev.shape)).shape[1]
        self.cnn_head = nn.Sequential(nn.Linear(n_flat, cnn_dim), nn.ReLU())
        self.vector_head = nn.Sequential(nn.Linear(vec.shape[0], vector_dim), nn.ReLU())

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        image = self.cnn_head(self.cnn(observations["bev"].float()))
        return torch.cat([image, self.vector_head(observations["vector"].float())], dim=1)
