"""What every command's parsing shares: argparse and tyro whose errors are one line."""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import typing

import tyro

from escp.errors import ConfigError


class OneLineErrors(argparse.ArgumentParser):
    """argparse whose errors are one line (main prints it as `escp: error: ...`), not its usage
    block and a message of its own."""

    def error(self, message: str):  # type: ignore[override]
        raise ConfigError(f"{self.prog}: {message} (see `{self.prog} --help`)")


def tyro_command(function):
    """A subcommand parsed by tyro, whose error panels become one ConfigError line."""

    def run(argv: list[str]) -> None:
        prog = f"escp {function.__name__.replace('_run', '')}"
        captured = io.StringIO()
        try:
            with contextlib.redirect_stderr(captured), contextlib.redirect_stdout(captured):
                parsed = _parse_with_tyro(function, argv, prog)
        except SystemExit as exit_:
            if exit_.code in (0, None):  # --help
                print(captured.getvalue(), end="")
                raise
            raise ConfigError(_first_panel_line(captured.getvalue(), prog)) from None
        function(*parsed[0], **parsed[1])

    return run


def _parse_with_tyro(function, argv: list[str], prog: str):
    """(args, kwargs) of `function` from argv, without calling it (errors raise SystemExit)."""
    import inspect

    signature = inspect.signature(function)
    bound: dict[str, object] = {}

    def record(*args, **kwargs):
        bound["call"] = signature.bind(*args, **kwargs)

    record.__signature__ = signature  # type: ignore[attr-defined]
    record.__annotations__ = typing.get_type_hints(function, include_extras=True)
    record.__doc__ = function.__doc__
    record.__name__ = function.__name__
    tyro.cli(record, args=argv, prog=prog)
    call = bound["call"]
    return call.args, call.kwargs


def _first_panel_line(text: str, prog: str) -> str:
    """The message of tyro's error panel on one line: for a value that does not parse, the flag,
    the value and what it accepts ("--envs got 'abc'; expected INT or None"); else the first
    line after the panel's title and rule."""
    lines = [line.strip().strip("│╭╮╰╯").strip() for line in text.splitlines()]
    flat = " ".join(lines)
    bad = re.search(r"Error parsing (--[\w.-]+): (.*?)(?: -{3,}| Got errors|$)", flat)
    accepted = bad and re.search(rf"Argument helptext: {re.escape(bad[1])} (\S+)", flat)
    if bad and accepted:
        value = re.search(r" from \[(.*?)\]\.?\s*$", bad[2])
        said = f"got {value[1]}" if value else bad[2].strip().rstrip(".")
        return f"{bad[1]} {said}; expected {_accepted(accepted[1])} (see `{prog} --help`)"
    lines = [line for line in lines if line]
    body = [line for line in lines[1:] if not set(line) <= set("-─ ")]
    if body:
        message = f"{body[0]} {body[1]}" if body[0].endswith(":") and len(body) > 1 else body[0]
        return f"{message} (see `{prog} --help`)"
    return f"{lines[0] if lines else 'invalid arguments'} (see `{prog} --help`)"


def _accepted(metavar: str) -> str:
    """tyro's metavar in words: "{None}|INT" -> "INT or None", "{a,b}" -> "one of a, b"."""
    parts = [part.strip("{}") for part in metavar.split("|")]
    words = [f"one of {part.replace(',', ', ')}" if "," in part else part for part in parts]
    words.sort(key=lambda word: word == "None")  # None last
    return " or ".join(words)
