"""``zoo models``: the zoo's models as a table (name, thread, parameters, input)."""
from __future__ import annotations

from zoo.cli.common import UsageError, Verb
from zoo.registry import describe

__all__ = ["VERB", "run"]


def run(argv: list[str]) -> int:
    if argv:
        raise UsageError(f"zoo models takes no arguments, got {' '.join(argv)}")
    from rich.console import Console
    from rich.table import Table

    table = Table(title="GraspZoo models")
    for col, justify in (("name", "left"), ("thread", "left"), ("parameters", "right"), ("input", "left")):
        table.add_column(col, justify=justify)
    for row in describe():
        table.add_row(row["name"], row["thread"], f"{row['parameters']:,}", row["input"])
    Console().print(table)
    return 0



VERB = Verb(
    name="models",
    help="list the zoo (name, thread, parameters, input)",
    run=run,
    usage="zoo models",
    options="zoo models takes no arguments; `zoo.models()` and `zoo.load(PATH)` are the Python side.",
    examples=("zoo models",),
)
