"""The settings as flags (`--sac.gamma 0.9`, `--objective.variant authors`): each setting of
the run's algorithm's settings type a flag, and no other; for `escp train` and `escp sweep`."""

from __future__ import annotations

from escp.errors import ConfigError


def check_misspelt(rest: list[str], own_flags: list[str]) -> None:
    """ConfigError for a flag that is neither the command's own nor a setting but close to one
    of its own (`--suit`): said as that, before a missing --suite is."""
    import difflib

    from escp.algos import every_setting

    settings = {"--" + name.replace("_", "-") for name in every_setting()}
    for word in rest:
        flag = word.split("=", 1)[0].replace("_", "-")
        if not flag.startswith("--") or flag in settings:
            continue
        close = difflib.get_close_matches(flag, own_flags, n=1, cutoff=0.75)
        if close:
            raise ConfigError(f"unknown flag {flag}: did you mean {close[0]}?")


def setting_flags(base) -> dict[str, tuple[str, object]]:
    """Every setting as flag name -> (dotted config name, current value)."""
    from escp.core.config_io import flatten, to_dict

    flat = flatten(to_dict(base))
    return {"--" + name.replace("_", "-"): (name, value) for name, value in flat.items()}


def convert(flag: str, kind: str, values: list[str]) -> object:
    """One flag's value(s) as the setting's declared type (config.SETTING_TYPES), or
    ConfigError naming what is accepted (ranges are the config's own checks)."""
    from escp.core.config import SETTING_TYPES

    setting = SETTING_TYPES[kind]
    if not setting.many and len(values) != 1:
        raise ConfigError(f"{flag} takes one value, got {len(values)}: {values}")
    try:
        return setting.parse(values if setting.many else values[0])
    except ValueError:
        shown = values if setting.many else repr(values[0])
        takes = setting.takes.format(flag=flag)
        raise ConfigError(f"{flag} takes {takes}, got {shown}") from None


def apply_flags(base, rest: list[str]):
    """The configuration `base` with the `--setting value ...` flags applied; every problem
    (unknown flag, missing or ill-typed value, a value out of range) is one ConfigError."""
    from escp.algos import check_settings
    from escp.core.config import replace, setting_types

    known, types = setting_flags(base), setting_types(type(base))
    changes: dict[str, object] = {}
    i = 0
    while i < len(rest):
        flag, i = rest[i], i + 1
        values: list[str] = []
        if "=" in flag:
            flag, first = flag.split("=", 1)
            values = [first]
        flag = flag.replace("_", "-")
        if flag not in known:  # another entry's setting, or none: said which
            check_settings(base.algo, [flag[2:].replace("-", "_")])
            raise ConfigError(f"unknown setting {rest[i - 1]!r}")
        while i < len(rest) and not rest[i].startswith("--"):
            values.append(rest[i])
            i += 1
        if not values:
            raise ConfigError(f"{flag} needs a value")
        name = known[flag][0]
        changes[name] = convert(flag, types[name], values)
    return replace(base, **changes) if changes else base


def settings_help(base) -> str:
    """Every setting of `base.algo` (its settings type's), as its flag with the value it has
    here and its doc."""
    import textwrap

    from escp.core.config import setting_docs, setting_types

    docs, types = setting_docs(type(base)), setting_types(type(base))
    lines = [
        f"settings of --algo {base.algo} on --suite {base.suite} (the values this command "
        "would use; each flag takes a VALUE, lists of widths several, switches True|False):"
    ]
    for name, (dotted, value) in setting_flags(base).items():
        shown = " ".join(map(str, value)) if isinstance(value, tuple) else value
        lines.append(f"  {name} {shown}  ({types[dotted]})")
        lines += textwrap.wrap(
            docs.get(dotted, ""), 92, initial_indent=" " * 6, subsequent_indent=" " * 6
        )
    return "\n".join(lines)
