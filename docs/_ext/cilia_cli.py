"""The ``cilia-cli`` directive: every verb of the ``cilia`` command with its ``--help`` text.

The text is the one the command itself prints (click's formatter, at 100 columns), read at
build time, so the page cannot drift from the options the command takes.
"""

from __future__ import annotations

import click
from docutils import nodes
from docutils.parsers.rst import Directive
from typer.main import get_command


def command_help(command: click.Command, name: str) -> str:
    """The ``--help`` text of ``command`` as ``cilia NAME --help`` prints it."""
    parent = click.Context(click.Command("cilia"), info_name="cilia")
    context = click.Context(command, info_name=name, parent=parent, terminal_width=100,
                            max_content_width=100)  # fmt: skip
    return command.get_help(context)


class CiliaCli(Directive):
    """Insert a section per ``cilia`` verb, each with its help text as a literal block."""

    has_content = False

    def run(self) -> list[nodes.Node]:
        from cilia.cli import app

        group = get_command(app)
        out: list[nodes.Node] = []
        for name in sorted(group.commands):
            command = group.commands[name]
            section = nodes.section(ids=[f"cli-{name}"], names=[f"cilia {name}"])
            section += nodes.title(text=f"cilia {name}")
            summary = (command.short_help or command.help or "").strip().split("\n\n")[0]
            section += nodes.paragraph(text=" ".join(summary.split()))
            text = command_help(command, name)
            section += nodes.literal_block(text, text)
            out.append(section)
        return out


def setup(app):
    app.add_directive("cilia-cli", CiliaCli)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
