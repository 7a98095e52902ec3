"""Intent models and controllers behind two small protocols, composed into named pipelines."""

from .base import (
    BatchPipeline,
    Command,
    CommandBlock,
    Context,
    Controller,
    Intent,
    IntentModel,
    Observation,
    ObservationBlock,
    Pipeline,
)
from .registry import REGISTRY, Entry, find_pipeline, make_pipeline, parse_params, pipelines, register

__all__ = [
    "REGISTRY",
    "BatchPipeline",
    "Command",
    "CommandBlock",
    "Context",
    "Controller",
    "Intent",
    "Entry",
    "IntentModel",
    "Observation",
    "ObservationBlock",
    "Pipeline",
    "find_pipeline",
    "make_pipeline",
    "parse_params",
    "pipelines",
    "register",
]
