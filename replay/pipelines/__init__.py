"""Intent models and controllers behind two small protocols, composed into named pipelines."""

from .base import Command, Context, Controller, Intent, IntentModel, Observation, Pipeline
from .registry import make_pipeline, parse_params, pipelines, register

__all__ = [
    "Command",
    "Context",
    "Controller",
    "Intent",
    "IntentModel",
    "Observation",
    "Pipeline",
    "make_pipeline",
    "parse_params",
    "pipelines",
    "register",
]
