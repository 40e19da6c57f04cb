"""The "direct actions" baseline of the paper's ablation table: goal-conditioned behaviour
cloning (SPTM-style), no graph. The same compact encoder embeds o_t and o_G; three dense
layers map the pair to (linear, angular). Trained on pairs (o_i, o_j) of one episode,
j - i within `horizon`, labelled with the action taken at i."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from models.config import ModelConfig
from models.networks import CompactEncoder, MobileNetEncoder, PairMLP, ViNGNet


class GoalPolicy(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        if config.encoder == "paper":
            self.encoder = MobileNetEncoder(3, config.latent)
        else:
            self.encoder = CompactEncoder(3, config.channels, config.latent)
        self.head = PairMLP(config.latent, config.hidden, 2)

    prepare = ViNGNet.prepare
    fit = ViNGNet.fit

    def forward(self, images_t, images_goal) -> torch.Tensor:
        e = self.encoder(self.prepare(np.concatenate([images_t, images_goal])))
        n = len(e) // 2
        return self.head(e[:n], e[n:])


def train_policy(
    policy: GoalPolicy,
    data,
    steps: int,
    lr: float,
    batch: int,
    horizon: int,
    rng: np.random.Generator,
) -> float:
    """Behaviour cloning on (o_i, o_j, a_i), j - i in [1, horizon]. Returns the last loss."""
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    lengths = data.lengths
    p = lengths / lengths.sum()
    loss = torch.zeros(())
    policy.train()
    for _ in range(steps):
        e = rng.choice(len(lengths), size=batch, p=p)
        off = rng.integers(1, horizon + 1, batch)
        off = np.minimum(off, lengths[e] - 1)
        i = (rng.random(batch) * (lengths[e] - off)).astype(int)
        j = i + off
        a = torch.as_tensor(
            np.stack([data.episodes[k].actions[t] for k, t in zip(e, i, strict=True)]),
            dtype=torch.float32,
        )
        pred = policy(data.images(e, i), data.images(e, j))
        loss = (pred - a).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    policy.eval()
    return loss.item()
