"""The ``ikmo`` command line: a thin layer over the library.

Each area module exposes ``register(app)`` that adds its commands; importing an area must
stay cheap (heavy imports happen inside the commands).
"""

from __future__ import annotations

import importlib

import typer

app = typer.Typer(
    name="ikmo",
    help="Human motion from text, a pelvis trajectory and keyframe poses (IKMo).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# Modules that contribute commands, in the order `ikmo --help` lists them.
AREAS: list[str] = [
    "ikmo.generate_cli",
    "ikmo.edit_cli",
    "ikmo.serve.cli",
    "ikmo.kin_cli",
    "ikmo.train.cli",
    "ikmo.data.cli",
    "ikmo.agents.cli",
    "ikmo.export.cli",
    "ikmo.eval.cli",
    "ikmo.viewer",
]

for _module in AREAS:
    importlib.import_module(_module).register(app)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
