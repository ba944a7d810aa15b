"""mtirl: a plugin-based benchmark suite for multitask inverse reinforcement learning.

Importing the package is cheap (no torch): the command line's ``--help``, ``list`` and
``describe`` start fast, and the heavy modules load where a command needs them.
"""

API_VERSION = "0.2"
"""Version of the plugin API (:mod:`mtirl.plugin`), MAJOR.MINOR. While the major is 0 every minor
bump may break plugins (0.1 -> 0.2 did); from 1.0 on only a major bump breaks, and a minor one
only adds. docs/PLUGINS.md lists the changes."""

__version__ = "0.1.0"


def api_compatible(built_for: str, current: str = API_VERSION) -> bool:
    """Whether a plugin built for plugin API `built_for` ("0.2") runs on `current`: the same
    version while the major is 0; from 1.0 on the same major and a minor at least as new."""
    try:
        want = tuple(int(p) for p in str(built_for).split("."))
        have = tuple(int(p) for p in current.split("."))
    except ValueError:
        return False
    if len(want) != 2 or len(have) != 2:
        return False
    if want[0] == 0 or have[0] == 0:
        return want == have
    return want[0] == have[0] and want[1] <= have[1]


__all__ = ["API_VERSION", "__version__", "api_compatible"]
