"""T (traversability) and P (relative pose) on one shared encoder (paper IV-A, IV-E).

T(o_i, o_j): logits over distance bins 0..d_max, the number of control steps from o_i to
o_j (d_max = "not traversable", negatives). Its expected value is the graph's edge weight.
P(o_i, o_j): the pose (dx, dy, dtheta) of o_j in o_i's frame.

Two encoders:
  paper    MobileNetV2 features, 1024-d latent (the paper's encoder; a GPU configuration)
  compact  four stride-2 convolutions, chosen by `benchmarks/learner_speed.py` for 2 CPU cores
Two fusions:
  early    the image pair stacked into 6 channels, one encoder pass per pair (the paper)
  late     each image encoded once to an embedding; a small pair head reads two embeddings,
           so a graph of N nodes costs N encoder passes, not N^2
Each head is three dense layers, as in the paper.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
from torch import nn

from models.config import ModelConfig

# ImageNet statistics: inputs are normalised the same way whichever encoder is used
_MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
_STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


class CompactEncoder(nn.Module):
    def __init__(self, in_ch: int, channels: list[int], latent: int):
        super().__init__()
        layers, c = [], in_ch
        for k in channels:
            layers += [
                nn.Conv2d(c, k, 3, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(k),
                nn.ReLU(inplace=True),
            ]
            c = k
        self.conv = nn.Sequential(*layers)
        # keep a coarse layout (3 x 4 cells): where things are matters for pose and place
        self.pool = nn.AdaptiveAvgPool2d((3, 4))
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(c * 12, latent), nn.ReLU(inplace=True))

    def forward(self, x):
        return self.fc(self.pool(self.conv(x)))


class MobileNetEncoder(nn.Module):
    def __init__(self, in_ch: int, latent: int):
        super().__init__()
        from torchvision.models import mobilenet_v2

        net = mobilenet_v2(weights=None)  # no download: trained from scratch on robot data
        if in_ch != 3:
            net.features[0][0] = nn.Conv2d(in_ch, 32, 3, stride=2, padding=1, bias=False)
        self.features = net.features
        self.fc = nn.Sequential(
            nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(1280, latent), nn.ReLU(inplace=True)
        )

    def forward(self, x):
        return self.fc(self.features(x))


def _mlp(n_in: int, hidden: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(n_in, hidden),
        nn.ReLU(inplace=True),
        nn.Linear(hidden, hidden),
        nn.ReLU(inplace=True),
        nn.Linear(hidden, n_out),
    )


class PairMLP(nn.Module):
    """Three dense layers on the concatenated embeddings [e_i, e_j] of a pair.

    The first layer is linear in the concatenation, so it splits into a part for e_i and a
    part for e_j: `indexed()` projects each frame once and sums the projections per pair,
    which is what lets training score all B^2 pairs of a batch (and a graph score its
    candidate edges) for the price of B projections plus the two small layers per pair.
    """

    def __init__(self, latent: int, hidden: int, n_out: int):
        super().__init__()
        self.from_i = nn.Linear(latent, hidden)
        self.from_j = nn.Linear(latent, hidden, bias=False)
        self.rest = nn.Sequential(
            nn.ReLU(inplace=True),
            nn.Linear(hidden, hidden),
            nn.ReLU(inplace=True),
            nn.Linear(hidden, n_out),
        )

    def forward(self, e_i: torch.Tensor, e_j: torch.Tensor) -> torch.Tensor:
        return self.rest(self.from_i(e_i) + self.from_j(e_j))

    def indexed(self, emb: torch.Tensor, ii, jj, emb_j: torch.Tensor | None = None) -> torch.Tensor:
        """Outputs for pairs (emb[ii[k]], emb_j[jj[k]]) (emb_j defaults to emb)."""
        a = self.from_i(emb)
        b = self.from_j(emb if emb_j is None else emb_j)
        return self.rest(a[ii] + b[jj])


class ViNGNet(nn.Module):
    """T and P with a shared encoder. Images are uint8 N x H x W x 3 or float N x 3 x H x W."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        in_ch = 6 if config.fusion == "early" else 3
        if config.encoder == "paper":
            self.encoder = MobileNetEncoder(in_ch, config.latent)
        else:
            self.encoder = CompactEncoder(in_ch, config.channels, config.latent)
        if config.fusion == "early":
            self.traversability_head = _mlp(config.latent, config.hidden, config.bins)
            self.pose_head = _mlp(config.latent, config.hidden, 3)
        else:
            self.traversability_head = PairMLP(config.latent, config.hidden, config.bins)
            self.pose_head = PairMLP(config.latent, config.hidden, 3)
        self.register_buffer(
            "bin_values", torch.arange(config.bins, dtype=torch.float32), persistent=False
        )

    # inputs --------------------------------------------------------------------------
    def prepare(self, images) -> torch.Tensor:
        """uint8 N x H x W x 3 (numpy or torch) at the model's input size to normalised float
        N x 3 x H x W. A frame of another size is refused: resize it with `fit()` first (the
        encoder would accept it and silently see another scale)."""
        if isinstance(images, np.ndarray) and not images.flags.writeable:
            images = images.copy()  # a read-only memory map (cached frames): torch needs its own
        x = torch.as_tensor(images)
        if x.dtype == torch.uint8:
            x = x.permute(0, 3, 1, 2).float().div_(255.0)
        if tuple(x.shape[-2:]) != (self.config.height, self.config.width):
            raise ValueError(
                f"images are {x.shape[-1]}x{x.shape[-2]}, the model takes {self.config.width}x{self.config.height}: fit() them first"
            )
        return (x - _MEAN.to(x.device)) / _STD.to(x.device)

    def fit(self, images: np.ndarray) -> np.ndarray:
        """Camera frames (N x H x W x 3 uint8) resized to the model's input, as the frame
        cache does for training (cv2 INTER_AREA), so deployment sees what training saw."""
        size = (self.config.width, self.config.height)
        if images.shape[1:3] == (size[1], size[0]):
            return images
        return np.stack([cv2.resize(im, size, interpolation=cv2.INTER_AREA) for im in images])

    # late fusion ---------------------------------------------------------------------
    def embed(self, images) -> torch.Tensor:
        """One embedding per image (late fusion only)."""
        if self.config.fusion != "late":
            raise ValueError("embed() needs a late-fusion model")
        return self.encoder(self.prepare(images))

    def pair_head(self, e_i: torch.Tensor, e_j: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """T logits and P for pairs of embeddings (late fusion)."""
        return self.traversability_head(e_i, e_j), self.pose_head(e_i, e_j)

    def pair_head_indexed(
        self, emb: torch.Tensor, ii, jj, emb_j: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """T logits and P for the pairs (emb[ii], emb_j[jj]), projecting each row once."""
        return self.traversability_head.indexed(emb, ii, jj, emb_j), self.pose_head.indexed(
            emb, ii, jj, emb_j
        )

    # both fusions --------------------------------------------------------------------
    def forward(self, images_i, images_j) -> tuple[torch.Tensor, torch.Tensor]:
        """T logits (N x bins) and P (N x 3) for N image pairs."""
        if self.config.fusion == "late":
            x = self.prepare(torch.cat([torch.as_tensor(images_i), torch.as_tensor(images_j)]))
            e = self.encoder(x)
            n = len(e) // 2
            return self.pair_head(e[:n], e[n:])
        z = self.encoder(torch.cat([self.prepare(images_i), self.prepare(images_j)], dim=1))
        return self.traversability_head(z), self.pose_head(z)

    def expected_distance(self, logits: torch.Tensor) -> torch.Tensor:
        """Expected number of steps under T's bin probabilities: the graph's edge weight."""
        return torch.softmax(logits, dim=-1) @ self.bin_values


def build(config: ModelConfig) -> ViNGNet:
    return ViNGNet(config)
