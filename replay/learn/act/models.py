"""The three action-chunking policies of issue #8: ACT, ACT_force and AFC.

Every model maps the end-effector state at frame k (and, by model, the force history of
frames k−window+1..k and a camera image) to the positions of frames k+1..k+chunk, all in
normalised units. Tokens of the main Transformer encoder:

- ACT: [latent, state, image tokens…]; the force is never read.
- ACT_force: the same encoder and decoder, plus an independent force branch (an MLP over the
  history) whose feature is concatenated with every decoder output before the action head.
- AFC: [latent, state, force, image tokens…], the force token from a small force Transformer;
  a second decoder predicts, from the encoder memory, the force FEATURES of the next
  ``force_horizon`` frames (``force_target = "features"``, the study's target: each future
  frame's force through the force Transformer's own per-sample projection, taken as a fixed
  target, without gradient), or the raw 6-D force (``"force"``); its weighted Smooth-L1 loss
  joins ACT's loss. At inference the predicted features are mapped back to a force (N, N·m)
  by the least-squares inverse of that projection, for the debug stream and the viewer.

Training uses the CVAE encoder over [CLS, state, action tokens] (padded steps masked) and a
reparameterised latent; inference uses z = 0.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch import Tensor, nn

from .config import PolicyConfig
from .layers import (
    ForceMLP,
    ForceTransformer,
    build_image_encoder,
    decoder_stack,
    encoder_stack,
    force_time_weights,
    kl_divergence,
    learned_positions,
    masked_l1,
    weighted_smooth_l1,
)


class ACTPolicy(nn.Module):
    """ACT: CVAE encoder, Transformer encoder over [latent, state (, images)], a decoder with
    ``chunk`` learnable queries and a linear action head."""

    extra_tokens = 0  # 1-D tokens beyond latent and state (AFC adds the force token)

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.width
        if cfg.cvae_layers > 0:
            self.cvae_cls = nn.Parameter(torch.zeros(1, 1, d))
            self.cvae_state = nn.Linear(cfg.state_dim, d)
            self.cvae_action = nn.Linear(cfg.action_dim, d)
            self.cvae_pos = learned_positions(cfg.chunk + 2, d)
            self.cvae = encoder_stack(cfg, cfg.cvae_layers)
            self.cvae_out = nn.Linear(d, 2 * cfg.latent)
        self.latent_proj = nn.Linear(cfg.latent, d)
        self.state_proj = nn.Linear(cfg.state_dim, d)
        self.image_encoder = build_image_encoder(cfg)
        # one learnable position per 1-D token (latent, state, force), apart from the images'
        self.pos_1d = learned_positions(2 + self.extra_tokens, d)
        self.encoder = encoder_stack(cfg, cfg.enc_layers)
        self.queries = learned_positions(cfg.chunk, d)
        self.decoder = decoder_stack(cfg, cfg.dec_layers)
        self.head = self._action_head()

    # --- hooks of the subclasses ---

    def _action_head(self) -> nn.Module:
        return nn.Linear(self.cfg.width, self.cfg.action_dim)

    def _force_tokens(self, force: Tensor | None) -> list[Tensor]:
        return []

    def _head(self, h: Tensor, force: Tensor | None) -> Tensor:
        return self.head(h)

    def _future_force(self, memory: Tensor) -> Tensor | None:
        return None

    def _force_target(self, future_force: Tensor) -> Tensor:
        return future_force

    def _features_to_force(self, future: Tensor) -> Tensor:
        return future

    # --- the shared path ---

    def _check(self, state: Tensor, force: Tensor | None, images: Tensor | None) -> None:
        cfg = self.cfg
        if state.ndim != 2 or state.shape[1] != cfg.state_dim:
            raise ValueError(f"state must be (B, {cfg.state_dim}), got {tuple(state.shape)}")
        if cfg.uses_force:
            want = (state.shape[0], cfg.force_window, cfg.force_dim)
            if force is None or tuple(force.shape) != want:
                got = None if force is None else tuple(force.shape)
                raise ValueError(f"{cfg.model} needs force {want}, got {got}")
        if cfg.uses_images:
            want_img = (state.shape[0], *cfg.image_shape)
            if images is None or tuple(images.shape) != want_img:
                got = None if images is None else tuple(images.shape)
                raise ValueError(f"{cfg.model} with images needs images {want_img}, got {got}")

    def encode_latent(self, state: Tensor, actions: Tensor, is_pad: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """(z, mu, logvar), each (B, latent). z is sampled in training and is mu in eval."""
        b = state.shape[0]
        if self.cfg.cvae_layers == 0:
            zero = state.new_zeros(b, self.cfg.latent)
            return zero, zero, zero
        # padded targets may hold anything (even NaN); masked keys still multiply their values
        actions = actions.masked_fill(is_pad.unsqueeze(-1), 0.0)
        x = torch.cat(
            [self.cvae_cls.expand(b, -1, -1), self.cvae_state(state)[:, None], self.cvae_action(actions)],
            dim=1,
        )
        keep_first = is_pad.new_zeros(b, 2)  # CLS and state are never padding
        h = self.cvae(x + self.cvae_pos, src_key_padding_mask=torch.cat([keep_first, is_pad], dim=1))
        mu, logvar = self.cvae_out(h[:, 0]).chunk(2, dim=-1)
        if not self.training:
            return mu, mu, logvar
        return mu + (0.5 * logvar).exp() * torch.randn_like(mu), mu, logvar

    def decode(
        self, state: Tensor, force: Tensor | None, images: Tensor | None, z: Tensor
    ) -> tuple[Tensor, Tensor]:
        """(actions (B, chunk, action_dim), encoder memory (B, tokens, width))."""
        tokens = [self.latent_proj(z)[:, None], self.state_proj(state)[:, None], *self._force_tokens(force)]
        x = torch.cat(tokens, dim=1) + self.pos_1d
        if self.image_encoder is not None:
            x = torch.cat([x, self.image_encoder(images)], dim=1)
        memory = self.encoder(x)
        h = self.decoder(self.queries.expand(state.shape[0], -1, -1), memory)
        return self._head(h, force), memory

    def forward(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """Losses of one batch (the data module's contract): ``loss``, ``l1``, ``kl``."""
        state, force, images = batch["state"], batch.get("force"), batch.get("images")
        self._check(state, force, images)
        z, mu, logvar = self.encode_latent(state, batch["actions"], batch["is_pad"])
        actions, memory = self.decode(state, force, images, z)
        l1 = masked_l1(actions, batch["actions"], batch["is_pad"])
        kl = kl_divergence(mu, logvar)
        out = {"l1": l1, "kl": kl, "loss": l1 + self.cfg.kl_weight * kl}
        future = self._future_force(memory)
        if future is not None:
            w = force_time_weights(self.cfg.force_horizon)
            target = self._force_target(batch["future_force"])
            out["force"] = weighted_smooth_l1(future, target, batch["future_pad"], w)
            out["loss"] = out["loss"] + self.cfg.force_loss_weight * out["force"]
        return out

    def predict(
        self, state: Tensor, force: Tensor | None = None, images: Tensor | None = None
    ) -> tuple[Tensor, Tensor | None]:
        """Eval-mode chunk with z = 0 and no gradient: (actions (B, chunk, 3), future force
        (B, force_horizon, 6) for AFC, else None), normalised units. The training flag is
        restored afterwards."""
        was_training = self.training
        self.eval()
        try:
            with torch.no_grad():
                self._check(state, force, images)
                z = state.new_zeros(state.shape[0], self.cfg.latent)
                actions, memory = self.decode(state, force, images, z)
                future = self._future_force(memory)
                return actions, (None if future is None else self._features_to_force(future))
        finally:
            self.train(was_training)


class ACTForcePolicy(ACTPolicy):
    """ACT plus an independent force branch, fused late: the force feature is concatenated
    with each decoder output and a two-layer head maps the pair to the action, so the force
    can shape every step of the chunk differently."""

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__(cfg)
        self.force_branch = ForceMLP(cfg)

    def _action_head(self) -> nn.Module:
        cfg = self.cfg
        return nn.Sequential(
            nn.Linear(cfg.width + cfg.force_out, cfg.width), nn.GELU(), nn.Linear(cfg.width, cfg.action_dim)
        )

    def _head(self, h: Tensor, force: Tensor | None) -> Tensor:
        f = self.force_branch(force)[:, None].expand(-1, h.shape[1], -1)
        return self.head(torch.cat([h, f], dim=-1))


class AFCPolicy(ACTPolicy):
    """AFC: force as one encoder token beside state (and images), plus a force-prediction
    decoder over the encoder memory trained jointly (weight ``force_loss_weight``)."""

    extra_tokens = 1

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__(cfg)
        self.force_encoder = ForceTransformer(cfg)
        self.force_token = nn.Linear(cfg.force_out, cfg.width)
        self.force_queries = learned_positions(cfg.force_horizon, cfg.width)
        self.force_decoder = decoder_stack(cfg, 1)
        out = cfg.force_proj if cfg.force_target == "features" else cfg.force_dim
        self.force_head = nn.Linear(cfg.width, out)

    def _force_target(self, future_force: Tensor) -> Tensor:
        """The prediction's target: the future frames' force features (the force Transformer's
        per-sample projection, detached so the target cannot collapse to meet the prediction),
        or the normalised force itself."""
        if self.cfg.force_target != "features":
            return future_force
        with torch.no_grad():
            return self.force_encoder.proj(future_force)

    def _features_to_force(self, future: Tensor) -> Tensor:
        """Predicted features (B, H, force_proj) back to normalised force (B, H, 6): the least-
        squares solution of ``proj(f) = feature``."""
        if self.cfg.force_target != "features":
            return future
        proj = self.force_encoder.proj
        return (future - proj.bias) @ torch.linalg.pinv(proj.weight).T

    def _force_tokens(self, force: Tensor | None) -> list[Tensor]:
        return [self.force_token(self.force_encoder(force))[:, None]]

    def _future_force(self, memory: Tensor) -> Tensor:
        q = self.force_queries.expand(memory.shape[0], -1, -1)
        return self.force_head(self.force_decoder(q, memory))


_MODELS: dict[str, type[ACTPolicy]] = {"act": ACTPolicy, "act_force": ACTForcePolicy, "afc": AFCPolicy}


def build_model(cfg: PolicyConfig) -> ACTPolicy:
    """The untrained model that ``cfg.model`` names (seed torch first for reproducible weights)."""
    return _MODELS[cfg.model](cfg)


def param_groups(model: nn.Module, cfg: PolicyConfig) -> list[dict]:
    """AdamW parameter groups: the image backbone at ``lr_backbone``, everything else at ``lr``,
    both with ``weight_decay``. Without images there is one group."""
    backbone, policy = [], []
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        (backbone if name.startswith("image_encoder.backbone.") else policy).append(p)
    groups = [{"params": policy, "lr": cfg.lr, "weight_decay": cfg.weight_decay}]
    if backbone:
        groups.append({"params": backbone, "lr": cfg.lr_backbone, "weight_decay": cfg.weight_decay})
    return groups


def make_optimizer(model: nn.Module, cfg: PolicyConfig) -> torch.optim.AdamW:
    """The study's optimiser: AdamW over :func:`param_groups`. The fused CPU kernel updates all
    parameters in one pass (a per-tensor loop costs about a quarter of a small model's step)."""
    return torch.optim.AdamW(param_groups(model, cfg), fused=True)


def seed_everything(seed: int) -> None:
    """Seed torch's global generator (weights, dropout, the CVAE's noise)."""
    torch.manual_seed(seed)


@contextlib.contextmanager
def deterministic(seed: int | None = None, threads: int = 2) -> Iterator[None]:
    """Deterministic algorithms and a fixed thread count (so CPU reductions sum in one order),
    optionally seeded; the previous settings are restored on exit."""
    import torch.utils.deterministic as det_flags

    prev_det = torch.are_deterministic_algorithms_enabled()
    prev_fill = det_flags.fill_uninitialized_memory
    prev_threads = torch.get_num_threads()
    torch.use_deterministic_algorithms(True)
    # NaN-filling every new tensor only guards against reading uninitialised memory, which no
    # op here does; it costs about a seventh of a CPU step
    det_flags.fill_uninitialized_memory = False
    torch.set_num_threads(threads)
    if seed is not None:
        seed_everything(seed)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(prev_det)
        det_flags.fill_uninitialized_memory = prev_fill
        torch.set_num_threads(prev_threads)


def random_batch(cfg: PolicyConfig, size: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """A batch of the training contract's shapes (uniform values in [0, 1), nothing padded),
    for timing and tests."""
    g = torch.Generator().manual_seed(seed)
    data = {
        "state": torch.rand(size, cfg.state_dim, generator=g),
        "force": torch.rand(size, cfg.force_window, cfg.force_dim, generator=g),
        "actions": torch.rand(size, cfg.chunk, cfg.action_dim, generator=g),
        "is_pad": torch.zeros(size, cfg.chunk, dtype=torch.bool),
        "future_force": torch.rand(size, cfg.force_horizon, cfg.force_dim, generator=g),
        "future_pad": torch.zeros(size, cfg.force_horizon, dtype=torch.bool),
    }
    if cfg.uses_images:
        data["images"] = torch.rand(size, *cfg.image_shape, generator=g)
    return data


def time_step(cfg: PolicyConfig, steps: int = 30, threads: int = 2, batch: int | None = None) -> float:
    """Milliseconds of one training step (forward, backward, clipping, AdamW) on a random batch
    of ``batch`` (default ``cfg.batch``) samples: the fastest of ``steps`` after a warm-up,
    which on a shared machine is the closest to the uncontended cost. Wall clock, so never
    part of a result file."""
    import time

    data = random_batch(cfg, batch or cfg.batch)
    with deterministic(0, threads=threads):
        model = build_model(cfg).train()
        opt = make_optimizer(model, cfg)
        best = float("inf")
        for i in range(steps + 3):
            t0 = time.perf_counter()
            loss = model(data)["loss"]
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip)
            opt.step()
            if i >= 3:
                best = min(best, time.perf_counter() - t0)
    return 1000.0 * best


if __name__ == "__main__":  # python -m replay.learn.act.models [threads=N] [key=json-value ...]
    import json
    import sys

    def _value(text: str) -> object:
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return text  # a bare string such as image_encoder=small-cnn

    kw = {k: _value(v) for k, v in (arg.split("=", 1) for arg in sys.argv[1:])}
    threads = int(kw.pop("threads", 2))
    for name in ("act", "act_force", "afc"):
        cfg = PolicyConfig(model=name, **kw)
        n = sum(p.numel() for p in build_model(cfg).parameters())
        ms = time_step(cfg, threads=threads)
        print(f"{name:10s} {n:9d} parameters  {ms:7.1f} ms/step (batch {cfg.batch}, {threads} threads)")
