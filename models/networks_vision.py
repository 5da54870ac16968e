"""Torch networks of the obstacle detector: a small ViT and a tiny CNN baseline (training code only).

A torch module of ``models`` (listed in ``tests/test_project_rules.py``'s
``TORCH_ALLOWED_IN_MODELS``); the agent runs the exported ONNX through
``models.onnx_detector`` and never imports this.

Both take the camera frame as the flat float32 vector of the ``camera-rgb`` spec
(``models.onnx_detector.CAMERA_RGB_V1``: RGB / 255, row-major H x W x 3, 39 x 52 px) and
return two heads: ``sector_logits`` [B, 3] (obstacle in the left, centre, right sector;
sigmoid) and ``distance_logits`` [B, 5] (nearest obstacle's distance bin; softmax).

The ViT follows the paper's sect. 4.3 (and Dosovitskiy et al.): the frame is cut into
patches, each linearly embedded (a strided convolution is exactly that), a learnt class
token and position embeddings are added, pre-norm encoder blocks (LayerNorm ->
multi-head self-attention -> residual, LayerNorm -> MLP (GELU) -> residual), a final
LayerNorm and a linear head on the class token. Patches are 13 px high and 4 px wide:
3 rows x 13 columns = 39 tokens, so the horizontal direction (which decides the sector)
is resolved finely and the vertical (which mostly tells distance by where an obstacle
meets the floor) coarsely; our choice, the paper gives no sizes. Attention is written
out (no ``nn.TransformerEncoder``), which keeps the ONNX graph plain: no fused fast path.
"""

from __future__ import annotations

from typing import Any, cast

import math

import torch
from torch import nn

IMAGE_HEIGHT_PX = 39
IMAGE_WIDTH_PX = 52
N_SECTORS = 3
N_DISTANCE_BINS = 5


def _to_chw(x: torch.Tensor, height: int, width: int) -> torch.Tensor:
    return x.reshape(-1, height, width, 3).permute(0, 3, 1, 2)


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        if dim % heads:
            from models.errors import ConfigError

            raise ConfigError(f"ViT: embedding dim {dim} must be a multiple of the number of heads {heads}")
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, d = x.shape
        qkv = self.qkv(x).reshape(b, t, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]  # [B, heads, T, d_head]
        weights = torch.softmax(q @ k.transpose(-2, -1) / math.sqrt(d // self.heads), dim=-1)
        return cast(torch.Tensor, self.proj((weights @ v).transpose(1, 2).reshape(b, t, d)))


class EncoderBlock(nn.Module):
    """Pre-norm transformer encoder block."""

    def __init__(self, dim: int, heads: int, mlp_dim: int, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = Attention(dim, heads)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = nn.Sequential(nn.Linear(dim, mlp_dim), nn.GELU(), nn.Dropout(dropout), nn.Linear(mlp_dim, dim))
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.drop(self.attn(self.norm1(x)))
        return cast(torch.Tensor, x + self.drop(self.mlp(self.norm2(x))))


class ViTDetector(nn.Module):
    def __init__(self, dim: int = 48, depth: int = 3, heads: int = 4, mlp_dim: int = 96, patch_h: int = 13, patch_w: int = 4,
                 height: int = IMAGE_HEIGHT_PX, width: int = IMAGE_WIDTH_PX, dropout: float = 0.0) -> None:
        super().__init__()
        if height % patch_h or width % patch_w:
            from models.errors import ConfigError

            raise ConfigError(f"ViT: patches {patch_h}x{patch_w} px must tile the {height}x{width} px frame")
        self.config = {"dim": dim, "depth": depth, "heads": heads, "mlp_dim": mlp_dim, "patch_h": patch_h, "patch_w": patch_w,
                       "height": height, "width": width, "dropout": dropout}
        self.height, self.width = height, width
        tokens = (height // patch_h) * (width // patch_w)
        self.patch_embed = nn.Conv2d(3, dim, kernel_size=(patch_h, patch_w), stride=(patch_h, patch_w))
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos_embed = nn.Parameter(torch.randn(1, tokens + 1, dim) * 0.02)
        self.blocks = nn.ModuleList(EncoderBlock(dim, heads, mlp_dim, dropout) for _ in range(depth))
        self.norm = nn.LayerNorm(dim)
        self.head = nn.Linear(dim, N_SECTORS + N_DISTANCE_BINS)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = _to_chw(x, self.height, self.width) - 0.5
        tokens = self.patch_embed(x).flatten(2).transpose(1, 2)  # [B, T, dim], row-major over the patch grid
        cls = self.cls_token.expand(tokens.shape[0], -1, -1)
        z = torch.cat([cls, tokens], dim=1) + self.pos_embed
        for block in self.blocks:
            z = block(z)
        out = self.head(self.norm(z[:, 0]))
        return out[:, :N_SECTORS], out[:, N_SECTORS:]

    def architecture(self) -> dict[str, Any]:
        return {"class": "ViTDetector", **self.config}


class TinyCNN(nn.Module):
    """The baseline: three strided 3x3 convolutions (ReLU), then an MLP head on the flattened map."""

    def __init__(self, channels: tuple[int, ...] = (16, 32, 32), hidden: int = 64, height: int = IMAGE_HEIGHT_PX,
                 width: int = IMAGE_WIDTH_PX) -> None:
        super().__init__()
        self.config = {"channels": list(channels), "hidden": hidden, "height": height, "width": width}
        self.height, self.width = height, width
        layers: list[nn.Module] = []
        c_in = 3
        for c in channels:
            layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1), nn.ReLU()]
            c_in = c
        self.features = nn.Sequential(*layers)
        with torch.no_grad():
            flat = self.features(torch.zeros(1, 3, height, width)).numel()
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(flat, hidden), nn.ReLU(), nn.Linear(hidden, N_SECTORS + N_DISTANCE_BINS))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.head(self.features(_to_chw(x, self.height, self.width) - 0.5))
        return out[:, :N_SECTORS], out[:, N_SECTORS:]

    def architecture(self) -> dict[str, Any]:
        return {"class": "TinyCNN", **self.config}


def build_detector(architecture: dict[str, Any]) -> nn.Module:
    arch = dict(architecture)
    kind = arch.pop("class", None)
    if kind == "ViTDetector":
        return ViTDetector(**arch)
    if kind == "TinyCNN":
        arch["channels"] = tuple(arch["channels"])
        return TinyCNN(**arch)
    from models.errors import ArchitectureError

    raise ArchitectureError(f"unknown detector class {kind!r} in architecture {architecture}")


def parameter_count(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())
