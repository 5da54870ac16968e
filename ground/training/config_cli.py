"""A dataclass as a command line: each field is an option, its docstring the ``--help``.

The idea is CleanRL's (``tyro`` parses a config dataclass); we do the same with argparse
so the ground station needs no extra dependency. A field's documentation is the string
literal written right under it, read from the class source with ``ast``. Presets are
named dicts of defaults applied before the user's flags, so explicit flags always win.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
from typing import Any, Callable

from models.errors import ConfigError


def field_docs(cls: type) -> dict[str, str]:
    """``{field name: docstring}`` from the string literals under each annotated field."""
    source = textwrap.dedent(inspect.getsource(cls))
    body = ast.parse(source).body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, following in zip(body, body[1:] + [None]):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(following, ast.Expr) and isinstance(following.value, ast.Constant) and isinstance(following.value.value, str):
                docs[node.target.id] = " ".join(following.value.value.split())
    return docs


def _parse_bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true/false, got {text!r}")


def parse_config(cls: type, argv: list[str], prog: str, description: str,
                 presets: dict[str, dict[str, Any]] | None = None,
                 add_arguments: Callable[[argparse.ArgumentParser], None] | None = None,
                 ) -> tuple[Any, str, dict[str, Any]]:
    """Parse ``argv`` into (an instance of dataclass ``cls``, the preset name or "", the other options).

    ``add_arguments(parser)`` may add options that are not fields of ``cls`` (``--log-level``);
    their values come back in the third item, by ``dest``.
    """
    presets = presets or {}
    docs = field_docs(cls)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", default="")
    known, _ = pre.parse_known_args(argv)
    if known.preset and known.preset not in presets:
        raise ConfigError(f"{prog}: unknown preset {known.preset!r}; choose from {', '.join(sorted(presets))}")
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    defaults.update(presets.get(known.preset, {}))
    preset_lines = "\n".join(
        f"  {name}: " + ", ".join(f"{k}={v}" for k, v in values.items()) for name, values in presets.items()
    )
    parser = argparse.ArgumentParser(
        prog=prog, description=description,
        epilog=f"presets (set defaults; your flags override them):\n{preset_lines}" if presets else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    if presets:
        parser.add_argument("--preset", default="", choices=[""] + sorted(presets),
                            help="start from a named set of defaults (listed below)")
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        default = defaults[f.name]
        help_text = f"{docs.get(f.name, '')} (default: {default!r})"
        if isinstance(f.default, bool):
            parser.add_argument(flag, dest=f.name, default=default, action=argparse.BooleanOptionalAction,
                                help=docs.get(f.name, "") + f" (default: {default})")
        else:
            kind = type(f.default) if f.default is not None else str
            parser.add_argument(flag, dest=f.name, default=default, type=kind, metavar=kind.__name__.upper(),
                                help=help_text)
    fields = {f.name for f in dataclasses.fields(cls)}
    if add_arguments:
        add_arguments(parser)
    args = vars(parser.parse_args(argv))
    args.pop("preset", None)
    options = {k: args.pop(k) for k in list(args) if k not in fields}
    return cls(**args), known.preset, options
