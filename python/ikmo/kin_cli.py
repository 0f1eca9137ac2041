"""``ikmo kin``: inspect the kinematics core (backend, thread count, skeleton tables)."""

from __future__ import annotations

import typer

kin_app = typer.Typer(help="Kinematics core: backend and skeleton tables.", no_args_is_help=True)


@kin_app.command("info")
def info() -> None:
    """Show the backend, thread count and both skeletons."""
    from rich.console import Console
    from rich.table import Table

    from ikmo import kinematics
    from ikmo.skeleton import HUMANML3D, KIT

    console = Console()
    threads = f"{kinematics.num_threads()} threads" if kinematics.backend() == "rust" else "no Rust extension"
    console.print(f"backend: [bold]{kinematics.backend()}[/] ({threads})")
    for skel in (HUMANML3D, KIT):
        table = Table(title=repr(skel))
        table.add_column("joint")
        table.add_column("name")
        table.add_column("parent")
        for i, (name, parent) in enumerate(zip(skel.joint_names, skel.parents, strict=True)):
            table.add_row(str(i), name, str(parent))
        console.print(table)


def register(app: typer.Typer) -> None:
    app.add_typer(kin_app, name="kin")
