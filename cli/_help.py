"""How the command line presents itself: ``-h`` as ``--help``, commands in the order of the TD's loop,
flags shown as flags, choices as ``a|b|c``, and an example at the end of every command's help.

Typer shows every option with a type column (``--quiet <bool>``, ``--to <blender|usd>``);
:class:`LoopGroup` rewrites, once per command it hands out, the metavar of flags to nothing and of
choices to ``a|b|c``, and gives a command without an epilog its example from :data:`EXAMPLES`. Being
the group's doing, it holds for every command registered on the app, whoever adds it.
"""

from __future__ import annotations

from typing import Any

import typer.core

HELP_OPTIONS: dict[str, Any] = {"help_option_names": ["-h", "--help"]}
"""``context_settings`` of the app: ``-h`` and ``--help`` both print the help (sub-commands inherit it)."""

LOOP_ORDER: tuple[str, ...] = ("examples", "paintover", "fit", "view", "render", "export", "demo", "batch", "dask-worker")
"""Commands in the order a TD meets them: get a mesh, paint, fit, look, export; then the demo and the farm.
A command not named here is listed after ``export``."""

EXAMPLES: dict[str, str] = {
    "examples": "shadingrig examples copy suzanne -o shot/",
    "examples list": "shadingrig examples",
    "examples copy": "shadingrig examples copy suzanne -o shot/",
    "paintover": "shadingrig paintover shot/job.json -o shot/paint/",
    "fit": "shadingrig fit shot/paint/job.json -o shot/fitted/",
    "view": "shadingrig view shot/fitted/rig.json --job shot/paint/job.json --open",
    "render": "shadingrig render shot/fitted/rig.json --sweep -90:90:7 -o sheet.png",
    "export": "shadingrig export shot/fitted/rig.json --to blender -o shot/blender/",
    "demo": "shadingrig demo -o shadingrig-demo",
    "batch": "shadingrig batch shots.jsonl -o fits/",
    "dask-worker": "shadingrig dask-worker tcp://HOST:8786",
}
"""Per command (``"group sub"`` for a sub-command), the example its help ends with (≤ 76 characters, one line
in an 80-column terminal)."""


def example_epilog(line: str) -> str:
    """The epilog of a command's help: ``Example:`` and the command line."""
    return f"Example:\n\n  {line}"


def _polish_params(command: Any, ctx: Any) -> None:
    """Flags without a type column, choices as ``a|b|c`` (no ``<...>``), a default given in words
    (``show_default="the job's"``) as ``[default: the job's]``."""
    for p in command.get_params(ctx):
        if getattr(p, "_shadingrig_polished", False):
            continue
        if isinstance(getattr(p, "show_default", None), str):  # a default in words: [default: the job's], no (...)
            text = p.show_default
            p._get_default_string = lambda *a, _text=text, **k: _text
        if getattr(p, "is_flag", False) and p.metavar is None:
            p.metavar = ""
        else:
            desc = getattr(p, "type_descriptor", None)
            choices = getattr(desc, "choices", None) if desc is not None else None
            if choices and p.metavar is None:
                p.metavar = "|".join(str(getattr(c, "value", c)) for c in choices)
        p._shadingrig_polished = True


class LoopGroup(typer.core.TyperGroup):
    """A Typer group listing its commands in :data:`LOOP_ORDER` and polishing each one's help."""

    def list_commands(self, ctx: Any) -> list[str]:
        names = super().list_commands(ctx)
        known = [n for n in LOOP_ORDER if n in names]
        unknown = [n for n in names if n not in LOOP_ORDER]
        if "export" in known:
            at = known.index("export") + 1
            return known[:at] + unknown + known[at:]
        return known + unknown

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        cmd = super().get_command(ctx, cmd_name)
        if cmd is not None:
            path = f"{self.name} {cmd_name}" if self.name and self.name != "shadingrig" else cmd_name
            if not cmd.epilog and path in EXAMPLES:
                cmd.epilog = example_epilog(EXAMPLES[path])
            _polish_params(cmd, ctx)
        return cmd

    def format_help(self, ctx: Any, formatter: Any) -> None:
        _polish_params(self, ctx)
        return super().format_help(ctx, formatter)
