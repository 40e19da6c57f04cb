"""The configuration of T and P (section `model`): no torch here, so loading a config is cheap."""

from __future__ import annotations

from dataclasses import dataclass

ENCODERS = ("paper", "compact")
FUSIONS = ("early", "late")


class CheckpointError(Exception):
    """A checkpoint that cannot be used: missing, damaged, or made for another config."""


@dataclass
class ModelConfig:
    encoder: str  # paper | compact
    fusion: str  # early | late
    width: int  # input image size (frames are resized to it)
    height: int
    latent: int  # encoder output (paper: 1024)
    hidden: int  # width of each head's dense layers
    d_max: int  # largest distance bin (paper: 50)
    channels: list[int]  # compact encoder's convolution widths

    def __post_init__(self):
        if self.encoder not in ENCODERS:
            raise ValueError(f"encoder: '{self.encoder}' is not one of {', '.join(ENCODERS)}")
        if self.fusion not in FUSIONS:
            raise ValueError(f"fusion: '{self.fusion}' is not one of {', '.join(FUSIONS)}")
        if self.d_max < 2:
            raise ValueError("d_max must be at least 2")

    @property
    def bins(self) -> int:
        return self.d_max + 1

    def describe(self) -> str:
        return f"{self.encoder}/{self.fusion} {self.width}x{self.height}"
