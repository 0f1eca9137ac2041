"""``ikmo serve``: a local HTTP server that loads the model once, so tools that generate
often (the Blender add-on, scripts, ``ikmo generate --server``) do not pay the start-up of
imports and weights on every call. See :mod:`ikmo.serve.app` for the endpoints."""

from ikmo.serve.app import ServeSettings, create_app, pipeline_runner
from ikmo.serve.client import ServeClient, ServerError
from ikmo.serve.request import GenerateRequest

__all__ = ["GenerateRequest", "ServeClient", "ServeSettings", "ServerError", "create_app", "pipeline_runner"]
