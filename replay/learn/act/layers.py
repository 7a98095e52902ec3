"""Building blocks of the action-chunking policies: Transformer stacks, the image encoders,
the two force encoders and the losses.

All tensors are batch-first. Inputs are min-max normalised to [0, 1] by the data module, so
the losses are in normalised units. Time runs along dimension 1 in 50 Hz policy frames.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from .config import PolicyConfig


def encoder_stack(cfg: PolicyConfig, layers: int, width: int | None = None) -> nn.TransformerEncoder:
    """A pre-norm Transformer encoder (pre-norm trains stably without warm-up at small widths)."""
    d = width or cfg.width
    ff = cfg.ff if width is None else 2 * d
    layer = nn.TransformerEncoderLayer(
        d, cfg.heads, ff, cfg.dropout, activation="gelu", batch_first=True, norm_first=True
    )
    # the nested-tensor fast path changes numerics between train and eval; we want one path
    return nn.TransformerEncoder(layer, layers, norm=nn.LayerNorm(d), enable_nested_tensor=False)


def decoder_stack(cfg: PolicyConfig, layers: int) -> nn.TransformerDecoder:
    layer = nn.TransformerDecoderLayer(
        cfg.width, cfg.heads, cfg.ff, cfg.dropout, activation="gelu", batch_first=True, norm_first=True
    )
    return nn.TransformerDecoder(layer, layers, norm=nn.LayerNorm(cfg.width))


def learned_positions(n: int, width: int) -> nn.Parameter:
    """``n`` learnable position embeddings of ``width``, one row per token."""
    return nn.Parameter(torch.randn(n, width) * 0.02)


# --- images ------------------------------------------------------------------------------------


class SmallCNN(nn.Module):
    """Grayscale image (B, H, W) in [0, 1] → ``n_tokens`` tokens (B, n, width).

    Three stride-2 convolutions and an adaptive pool to a 3×3 grid give nine tokens whatever
    the image size; each grid cell keeps its own learnable position. ``backbone`` is the part
    trained at ``lr_backbone`` (the study's second learning rate); the projection to the model
    width and the positions train at ``lr``. Weights start random: nothing is downloaded.
    """

    grid = 3

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__()
        c = 32
        self.backbone = nn.Sequential(
            nn.Conv2d(1, c // 2, 3, stride=2, padding=1),
            nn.GELU(),
            nn.Conv2d(c // 2, c, 3, stride=2, padding=1),
            nn.GELU(),
            nn.Conv2d(c, c, 3, stride=2, padding=1),
            nn.GELU(),
            nn.AdaptiveAvgPool2d(self.grid),
        )
        self.proj = nn.Linear(c, cfg.width)
        self.n_tokens = self.grid * self.grid
        self.pos = learned_positions(self.n_tokens, cfg.width)

    def forward(self, images: Tensor) -> Tensor:
        feat = self.backbone(images.unsqueeze(1))  # (B, C, g, g)
        tokens = feat.flatten(2).transpose(1, 2)  # (B, g·g, C), row-major grid cells
        return self.proj(tokens) + self.pos


# name → constructor(cfg); an entry must expose `.backbone` (for the backbone learning rate),
# `.n_tokens`, and map (B, H, W) to (B, n_tokens, cfg.width)
IMAGE_ENCODERS: dict[str, Callable[[PolicyConfig], nn.Module]] = {"small-cnn": SmallCNN}


def build_image_encoder(cfg: PolicyConfig) -> nn.Module | None:
    if not cfg.image_encoder:
        return None
    if cfg.image_encoder not in IMAGE_ENCODERS:
        known = ", ".join(sorted(IMAGE_ENCODERS))
        raise ValueError(f"unknown image encoder {cfg.image_encoder!r}; known: {known}")
    return IMAGE_ENCODERS[cfg.image_encoder](cfg)


# --- force -------------------------------------------------------------------------------------


class ForceMLP(nn.Module):
    """ACT_force's independent force branch: the flattened history (B, window, 6) → (B, force_out)."""

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Flatten(),
            nn.Linear(cfg.force_window * cfg.force_dim, cfg.force_proj),
            nn.GELU(),
            nn.Linear(cfg.force_proj, cfg.force_out),
            nn.GELU(),
        )

    def forward(self, force: Tensor) -> Tensor:
        return self.net(force)


class ForceTransformer(nn.Module):
    """AFC's force encoder: (B, window, 6) → (B, force_out).

    Each sample is projected to ``force_proj``, a CLS token is prepended, one encoder layer
    mixes them (with learnable positions over the window), and the CLS output is projected to
    ``force_out``.
    """

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__()
        self.proj = nn.Linear(cfg.force_dim, cfg.force_proj)
        self.cls = nn.Parameter(torch.zeros(1, 1, cfg.force_proj))
        self.pos = learned_positions(cfg.force_window + 1, cfg.force_proj)
        self.encoder = encoder_stack(cfg, 1, width=cfg.force_proj)
        self.out = nn.Linear(cfg.force_proj, cfg.force_out)

    def forward(self, force: Tensor) -> Tensor:
        x = self.proj(force)
        x = torch.cat([self.cls.expand(x.shape[0], -1, -1), x], dim=1) + self.pos
        return self.out(self.encoder(x)[:, 0])


# --- losses ------------------------------------------------------------------------------------


def masked_l1(pred: Tensor, target: Tensor, is_pad: Tensor) -> Tensor:
    """Mean absolute error over the non-padded steps only (B, T, C) with ``is_pad`` (B, T)."""
    keep = (~is_pad).unsqueeze(-1)
    # padded targets become the prediction itself (zero error, zero gradient), so even NaN
    # padding stays out of the loss and its gradient; a masking product would give 0 · NaN
    target = torch.where(keep, target, pred.detach())
    return (pred - target).abs().sum() / (keep.sum() * pred.shape[-1]).clamp_min(1)


def kl_divergence(mu: Tensor, logvar: Tensor) -> Tensor:
    """KL(N(mu, exp(logvar)) ‖ N(0, I)), summed over the latent and averaged over the batch."""
    return (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(-1).mean()


def force_time_weights(horizon: int) -> Tensor:
    """The study's temporal weights of the force-prediction loss: 1.4 for the near frames and
    0.9 for the rest; at the study's horizon of 50 frames that is 20 near frames and 30 far
    ones, and other horizons keep the same 40 % share of near frames."""
    near = round(horizon * 20 / 50)
    w = torch.full((horizon,), 0.9)
    w[:near] = 1.4
    return w


def weighted_smooth_l1(pred: Tensor, target: Tensor, pad: Tensor, weights: Tensor) -> Tensor:
    """Smooth-L1 (beta 1) over (B, T, C), each frame t scaled by ``weights[t]``, padded frames
    left out; divided by the number of kept elements, so the weights scale the loss itself."""
    keep = (~pad).unsqueeze(-1)
    per = F.smooth_l1_loss(pred, torch.where(keep, target, pred.detach()), reduction="none", beta=1.0)
    per = per * weights.to(pred).view(1, -1, 1)  # (B, T, C); padded elements are exactly 0
    return per.sum() / (keep.sum() * pred.shape[-1]).clamp_min(1)
