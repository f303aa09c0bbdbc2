"""Algorithms and suites from outside the package, seen by every command (`escp train`, `sweep`,
`algos`, `envs`, `report`, `escp.load`) without an edit inside it.

Two ways in, both ending in `register_algorithm` / `register_suite`:
- Python entry points, the packaging ecosystem's plugin hook, in the groups `escp.algorithms`
  and `escp.suites` of an installed distribution's pyproject.toml:

      [project.entry-points."escp.algorithms"]
      variance-only = "my_package.algo:SPEC"

  each naming an AlgoSpec (a Suite), or a callable that returns one or a list of them. `import
  escp` loads them once, after its own registries are built.
- A call from the user's own code: `escp.register_algorithm(spec)`, `escp.register_suite(suite)`
  (a suite also gets its gymnasium id, `escp/<name>-v0`).

A plugin that fails to load, or offers a name that is taken, is skipped with a warning that
names it: one broken plugin never stops the package or the other plugins.
"""

from __future__ import annotations

import warnings
from importlib.metadata import EntryPoint, entry_points

from escp.algos import ALGOS, AlgoSpec
from escp.envs.suites import SUITES, Suite, register_all
from escp.errors import ConfigError

ALGORITHMS_GROUP, SUITES_GROUP = "escp.algorithms", "escp.suites"


def register_algorithm(spec: AlgoSpec) -> None:
    """Add an algorithm to the registry (ConfigError for a name that is taken by another)."""
    if not isinstance(spec, AlgoSpec):
        raise ConfigError(f"register_algorithm takes an escp.algos.AlgoSpec, got {spec!r}")
    if ALGOS.get(spec.name, spec) is not spec:
        raise ConfigError(f"an algorithm called {spec.name!r} exists already: choose another name")
    ALGOS[spec.name] = spec


def register_suite(suite: Suite) -> None:
    """Add a suite to the registry and give it its gymnasium id (ConfigError for a name that
    is taken by another)."""
    if not isinstance(suite, Suite):
        raise ConfigError(f"register_suite takes an escp.envs.Suite, got {suite!r}")
    if SUITES.get(suite.name, suite) is not suite:
        raise ConfigError(f"a suite called {suite.name!r} exists already: choose another name")
    SUITES[suite.name] = suite
    register_all()


def load_plugins() -> None:
    """Register every installed entry point of the two groups (each at most once)."""
    for group, kind, register in (
        (ALGORITHMS_GROUP, AlgoSpec, register_algorithm),
        (SUITES_GROUP, Suite, register_suite),
    ):
        for point in entry_points(group=group):
            try:
                for item in _items(point, kind):
                    register(item)
            except Exception as error:  # a plugin's own bug: said, and the rest goes on
                warnings.warn(
                    f"escp: the plugin {point.name} = {point.value} ({group}) was not loaded: "
                    f"{type(error).__name__}: {error}",
                    RuntimeWarning,
                    stacklevel=2,
                )


def _items(point: EntryPoint, kind: type) -> list:
    loaded = point.load()
    if callable(loaded) and not isinstance(loaded, kind):
        loaded = loaded()
    items = list(loaded) if isinstance(loaded, (list, tuple)) else [loaded]
    wrong = [item for item in items if not isinstance(item, kind)]
    if wrong:
        raise ConfigError(f"it gives {wrong[0]!r}, not an {kind.__module__}.{kind.__name__}")
    return items
