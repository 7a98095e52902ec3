"""Pattern classifiers of co-manipulation: rules, scikit-learn models, voting, model files,
cross-validation and training (issue #5).

The light modules (``voting``, ``rules``, ``model_io``) import nothing heavy at import time, so
a controller can use them in the closed loop; ``train`` (grids, cross-validation, the training
report) is imported on demand.
"""

from .model_io import TRUSTED, CompiledForest, ModelBundle, load_model, save_model
from .rules import PATTERNS, RuleClassifier, best_split, encode_labels
from .voting import VotingBuffer, vote_block

__all__ = [
    "PATTERNS",
    "TRUSTED",
    "CompiledForest",
    "ModelBundle",
    "RuleClassifier",
    "VotingBuffer",
    "best_split",
    "encode_labels",
    "load_model",
    "save_model",
    "vote_block",
]
