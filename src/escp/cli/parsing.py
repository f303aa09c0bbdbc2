"""What every command's parsing shares: argparse whose errors are one line that names the flag,
the value and what it accepts."""

from __future__ import annotations

import argparse
import re

from escp.errors import ConfigError

# argparse's own messages for a value that does not parse, said as the flag, the value and
# what it accepts: "--envs got 'abc'; expected INT"
_INVALID = re.compile(r"argument ([^:]+): invalid (\w+) value: (.*)$")
_TYPES = {"int": "INT", "float": "FLOAT"}


class OneLineErrors(argparse.ArgumentParser):
    """argparse whose errors are one line (main prints it as `escp: error: ...`), not its usage
    block and a message of its own."""

    def error(self, message: str):  # type: ignore[override]
        raise ConfigError(f"{_said(message)} (see `{self.prog} --help`)")


def _said(message: str) -> str:
    invalid = _INVALID.match(message)
    if invalid:
        flag, kind, value = invalid.groups()
        return f"{flag.split('/')[0]} got {value}; expected {_TYPES.get(kind, kind)}"
    return message


def command_parser(prog: str, description: str) -> OneLineErrors:
    """The parser of one `escp` command: `prog` its name, `description` what --help says."""
    return OneLineErrors(prog=prog, description=description, allow_abbrev=False)
