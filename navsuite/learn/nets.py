"""Policy networks. Both take raw observations — (N, H, W, C) uint8, as the envs return them — and
scale them inside ``forward``, so datasets, replay buffers and actors never hold float frames.

``paper``: the network of Hussein et al. (2017), §4.1 and Table 2. Table 2's column is headed
"size of activation volume", but its values (7×9×20, 5×5×50, 4×5×70) cannot be activation sizes
of a 120×90 input; they read as kernel width × kernel height × number of filters, written in the
same width-first order as the table's "Input 120 × 90". So: conv 9×7 (height × width) with 20
filters, conv 5×5 with 50, conv 5×4 with 70, each followed by ReLU and 2×2 max pooling, a fully
connected layer of 500 with ReLU, and one output per action (softmax cross-entropy in training,
linear Q-values for DQN).

``fast``: strided convolutions in the style of the DQN network (8×8/4, 4×4/2, 3×3/1) with a
256-unit layer: much less compute per frame (``make bench`` measures both), for budgets where the
paper's net is too slow.

``fine``: three 3×3 convolutions (16, 32, 64 filters), each followed by ReLU and 2×2 max pooling;
the fully connected layer (256) sees the flattened map *and* each filter's maximum over the whole
image. Why: on reach the correct object the trophy and the distractor differ in a patch of about
10×14 pixels that can stand anywhere in the frame. A fully connected layer over a map must learn
such a detector at every position separately: ``fast`` does not learn it from a probe's 8 000
posed frames (chance, 50 %), and students of ``paper`` and ``fast`` reach the distractor about
half the time. The per-filter maximum fires wherever the object stands
(``experiments/results/correct_object.md`` has this net's probe and students). Its cost per
frame beside the others' is in ``make bench`` (``bench_learn.json``).
"""
from __future__ import annotations

import torch
from torch import nn

from navsuite.learn.configs import NETS


def _paper_features(channels: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(channels, 20, kernel_size=(9, 7)),
        nn.ReLU(),
        nn.MaxPool2d(2),
        nn.Conv2d(20, 50, kernel_size=5),
        nn.ReLU(),
        nn.MaxPool2d(2),
        nn.Conv2d(50, 70, kernel_size=(5, 4)),
        nn.ReLU(),
        nn.MaxPool2d(2),
        nn.Flatten(),
    )


def _fast_features(channels: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(channels, 32, kernel_size=8, stride=4),
        nn.ReLU(),
        nn.Conv2d(32, 64, kernel_size=4, stride=2),
        nn.ReLU(),
        nn.Conv2d(64, 64, kernel_size=3, stride=1, padding=1),
        nn.ReLU(),
        nn.Flatten(),
    )


def _fine_features(channels: int) -> nn.Module:
    return _MapAndMaxima(nn.Sequential(
        nn.Conv2d(channels, 16, kernel_size=3, padding=1),
        nn.ReLU(),
        nn.MaxPool2d(2),
        nn.Conv2d(16, 32, kernel_size=3, padding=1),
        nn.ReLU(),
        nn.MaxPool2d(2),
        nn.Conv2d(32, 64, kernel_size=3, padding=1),
        nn.ReLU(),
        nn.MaxPool2d(2),
    ))


class _MapAndMaxima(nn.Module):
    """A convolutional map, flattened, followed by each channel's maximum over the map: where
    things are, and whether they are anywhere."""

    def __init__(self, convolutions: nn.Module) -> None:
        super().__init__()
        self.convolutions = convolutions

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        maps = self.convolutions(x)
        return torch.cat([maps.flatten(1), maps.amax(dim=(2, 3))], dim=1)


_FEATURES = {"paper": _paper_features, "fast": _fast_features, "fine": _fine_features}
_HIDDEN = {"paper": 500, "fast": 256, "fine": 256}


class PolicyNet(nn.Module):
    """Convolutional features, one hidden fully connected layer, one output per action."""

    def __init__(self, name: str, obs_shape: tuple[int, int, int], n_actions: int) -> None:
        super().__init__()
        if name not in NETS:
            raise ValueError(f"unknown network {name!r}; choose from {NETS}")
        height, width, channels = obs_shape
        self.name = name
        self.obs_shape = tuple(obs_shape)
        self.n_actions = n_actions
        self.features = _FEATURES[name](channels)
        with torch.no_grad():
            flat = self.features(torch.zeros(1, channels, height, width)).shape[1]
        hidden = self.hidden_size = _HIDDEN[name]
        self.head = nn.Sequential(nn.Linear(flat, hidden), nn.ReLU(), nn.Linear(hidden, n_actions))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """(N, H, W, C) uint8 -> (N, n_actions) logits (or Q-values)."""
        return self.outputs(self.hidden(observations))

    def outputs(self, hidden: torch.Tensor) -> torch.Tensor:
        """The action outputs of :meth:`hidden`'s activations (a trainer that also feeds them to an
        :class:`AuxiliaryHead` computes them once)."""
        return self.head[2](hidden)

    def hidden(self, observations: torch.Tensor) -> torch.Tensor:
        """(N, H, W, C) uint8 -> (N, hidden) activations of the fully connected layer: what the
        action outputs read, and what an :class:`AuxiliaryHead` reads during training."""
        x = observations.permute(0, 3, 1, 2).float().div_(255.0)
        return self.head[1](self.head[0](self.features(x)))


class AuxiliaryHead(nn.Module):
    """Logits of a task's privileged auxiliary targets (one categorical per target) from a
    :class:`PolicyNet`'s hidden layer. A training device only: the policy's checkpoint holds the
    ``PolicyNet`` alone, so the deployed student never sees the privileged state."""

    def __init__(self, hidden: int, classes: tuple[int, ...]) -> None:
        super().__init__()
        if not classes or min(classes) < 2:
            raise ValueError(f"auxiliary targets need at least two classes each, got {classes}")
        self.classes = tuple(int(n) for n in classes)
        self.linear = nn.Linear(hidden, sum(self.classes))

    def forward(self, hidden: torch.Tensor) -> list[torch.Tensor]:
        """One (N, classes[i]) logit tensor per target."""
        return list(self.linear(hidden).split(self.classes, dim=1))


def entropy_bits(probabilities: torch.Tensor) -> torch.Tensor:
    """Entropy in bits of each row of action probabilities (the paper's Eq. 1)."""
    return -(probabilities * torch.log2(probabilities.clamp_min(1e-12))).sum(dim=-1)
