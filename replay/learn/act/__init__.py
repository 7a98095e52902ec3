"""Force-aware action-chunking policies (issue #8): ACT, ACT_force and AFC on co-transport logs.

``config`` imports nothing heavy; ``models`` (torch) and the data, training and model-file
modules are imported on demand, so ``import replay.learn`` never pulls torch.
"""

from .config import MODELS, PolicyConfig

__all__ = ["MODELS", "PolicyConfig"]
