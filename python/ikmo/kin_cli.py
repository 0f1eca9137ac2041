"""``ikmo kin``: inspect the kinematics core (skeletons, backend, a round-trip demo)."""

from __future__ import annotations

import typer

kin_app = typer.Typer(help="Kinematics core: skeleton tables and a round-trip check.", no_args_is_help=True)


@kin_app.command("info")
def info() -> None:
    """Show the backend, thread count and both skeletons."""
    from rich.console import Console
    from rich.table import Table

    from ikmo import _kin, kin
    from ikmo.skeleton import HUMANML3D, KIT

    console = Console()
    console.print(f"backend: [bold]{kin.backend()}[/] ({_kin.num_threads()} threads)")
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
