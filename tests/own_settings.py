"""Tests that run many entries with one dict of small settings give each entry the ones its
settings type has: passed any other, an entry refuses it (escp/algos/), as it should."""

from escp.algos import ALGOS


def its_own(algo: str, settings: dict) -> dict:
    """The settings of `settings` (dotted names) that `algo`'s settings type has (all of them
    for a name that is no entry, which the preset then refuses)."""
    if algo not in ALGOS:
        return dict(settings)
    reads = set(ALGOS[algo].reads)
    return {name: value for name, value in settings.items() if name in reads}
