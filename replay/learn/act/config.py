"""The configuration of the force-aware action-chunking policies (issue #8).

One frozen dataclass holds the architecture, the loss weights and the training hyper-parameters
of all three models (ACT, ACT_force, AFC). It imports nothing heavy, so a model file's
configuration can be read and checked without torch.

Frames are policy frames at 50 Hz (20 ms): ``chunk``, ``execute``, ``force_window`` and
``force_horizon`` count frames. The defaults are a CPU configuration that trains the
co-transport preset within its budget on two cores (width 64, one CVAE and one decoder
layer, no dropout, a narrower force Transformer); the study itself used width 512.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

MODELS = ("act", "act_force", "afc")
# spellings used elsewhere (pipeline names, the CLI) for the same models
_ALIASES = {"act-force": "act_force", "actforce": "act_force"}


@dataclass(frozen=True)
class PolicyConfig:
    """Architecture, losses and training of one policy.

    ``model`` is ``"act"`` (state and images only), ``"act_force"`` (ACT plus a late-fused
    force branch) or ``"afc"`` (force as one encoder token plus a force-prediction branch).
    ``image_encoder`` names an entry of ``models.IMAGE_ENCODERS``; ``""`` means no images, and
    ``image_shape`` is then ``(0, 0)``. ``noise`` is the half-width of the uniform noise added
    to normalised inputs in training, as a fraction of the normalised range [0, 1].
    """

    model: str
    width: int = 64
    heads: int = 4
    ff: int = 256
    enc_layers: int = 4
    dec_layers: int = 1
    cvae_layers: int = 1
    latent: int = 32
    chunk: int = 50
    execute: int = 10
    force_window: int = 50  # AFC and ACT_force: force history in (frames, last = now)
    force_horizon: int = 50  # AFC: force prediction out (frames after now)
    force_proj: int = 64  # AFC's force Transformer: per-sample projection width (study: 128)
    force_out: int = 128  # AFC's force Transformer output, ACT_force's force feature (study: 256)
    # on the CPU, drawing dropout masks costs about a third of a training step (study: 0.1)
    dropout: float = 0.0
    kl_weight: float = 10.0
    force_loss_weight: float = 0.3
    # AFC's force-prediction target: "features" (the study's: the next frames' force features) or "force"
    force_target: str = "features"
    state_dim: int = 12  # the 9-D state and the velocity (data.POLICY_STATE_COLUMNS)
    force_dim: int = 6
    action_dim: int = 3
    image_encoder: str = ""
    image_shape: tuple[int, int] = (0, 0)
    # training
    lr: float = 1e-4
    lr_backbone: float = 1e-5
    weight_decay: float = 1e-4
    clip: float = 10.0
    batch: int = 32
    noise: float = 0.02

    def __post_init__(self) -> None:
        model = _ALIASES.get(self.model, self.model)
        if model not in MODELS:
            raise ValueError(f"unknown policy model {self.model!r}; expected one of {', '.join(MODELS)}")
        object.__setattr__(self, "model", model)
        object.__setattr__(self, "image_shape", tuple(int(v) for v in self.image_shape))
        if self.width % self.heads:
            raise ValueError(f"width {self.width} is not divisible by heads {self.heads}")
        if self.force_proj % self.heads:
            raise ValueError(f"force_proj {self.force_proj} is not divisible by heads {self.heads}")
        positive = ("width", "heads", "ff", "enc_layers", "dec_layers", "latent", "chunk")
        positive += ("force_window", "force_horizon", "force_proj", "force_out", "batch")
        for name in positive:
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.cvae_layers < 0:
            raise ValueError(f"cvae_layers must be at least 0, got {self.cvae_layers}")
        if not 1 <= self.execute <= self.chunk:
            raise ValueError(f"execute {self.execute} must lie in 1..chunk ({self.chunk})")
        if self.force_target not in ("features", "force"):
            raise ValueError(f"force_target must be 'features' or 'force', not {self.force_target!r}")
        if len(self.image_shape) != 2:
            raise ValueError(f"image_shape must be (H, W), got {self.image_shape}")
        if self.image_encoder and min(self.image_shape) < 1:
            raise ValueError(f"image encoder {self.image_encoder!r} needs an image_shape, got (0, 0)")
        if not 0.0 <= self.noise < 0.03:
            raise ValueError(f"noise {self.noise} must lie in [0, 0.03) of the normalised range")

    @staticmethod
    def study(model: str, **overrides: Any) -> PolicyConfig:
        """The study's sizes where it gives them (width 512, a 4-layer encoder, the force
        Transformer's 128/256, ACT's dropout 0.1); far too slow to train on two CPU cores."""
        kw: dict[str, Any] = dict(width=512, heads=8, ff=2048, enc_layers=4, dec_layers=2, cvae_layers=2)
        kw |= dict(force_proj=128, force_out=256, dropout=0.1)
        return PolicyConfig(model=model, **(kw | overrides))

    @property
    def uses_force(self) -> bool:
        """Whether the model reads the force history (ACT does not)."""
        return self.model != "act"

    @property
    def uses_images(self) -> bool:
        return bool(self.image_encoder)

    def to_json(self) -> dict[str, Any]:
        """A plain JSON-able dict (``image_shape`` as a list)."""
        d = asdict(self)
        d["image_shape"] = list(self.image_shape)
        return d

    @staticmethod
    def from_json(d: dict[str, Any]) -> PolicyConfig:
        """The inverse of :meth:`to_json`; unknown keys are refused, missing ones take defaults."""
        known = {f.name for f in fields(PolicyConfig)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown PolicyConfig keys: {', '.join(unknown)}")
        if "model" not in d:
            raise ValueError("PolicyConfig needs a 'model'")
        kw = dict(d)
        if "image_shape" in kw:
            kw["image_shape"] = tuple(kw["image_shape"])
        return PolicyConfig(**kw)
