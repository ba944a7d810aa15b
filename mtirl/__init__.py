"""mtirl: a plugin-based benchmark suite for multitask inverse reinforcement learning.

Importing the package is cheap (no torch): the command line's ``--help``, ``list`` and
``describe`` start fast, and the heavy modules load where a command needs them.
"""

API_VERSION = "0.2"
"""Version of the plugin API (:mod:`mtirl.plugin`), bumped whenever a contract in mtirl.api changes
incompatibly (docs/PLUGINS.md lists the changes)."""

__version__ = "0.1.0"
__all__ = ["API_VERSION", "__version__"]
