"""Intent models and controllers behind two small protocols, composed into named pipelines."""

from .base import Command, Context, Controller, Intent, IntentModel, Observation, Pipeline
from .registry import REGISTRY, Entry, find_pipeline, make_pipeline, parse_params, pipelines, register

__all__ = [
    "REGISTRY",
    "Command",
    "Context",
    "Controller",
    "Intent",
    "Entry",
    "IntentModel",
    "Observation",
    "Pipeline",
    "find_pipeline",
    "make_pipeline",
    "parse_params",
    "pipelines",
    "register",
]
