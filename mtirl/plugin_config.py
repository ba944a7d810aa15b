"""The torch-free part of the public API: what a plugin's config module needs.

    from mtirl.plugin_config import AdversarialConfig, GeneratorConfig, param

Everything here is also exported by :mod:`mtirl.plugin`, which imports torch. A plugin that keeps
its config dataclasses in a module importing only this one lets ``mtirl describe`` read them
without torch, in a fraction of a second (docs/PLUGINS.md, "A config `mtirl describe` reads
without your networks").
"""

from mtirl import API_VERSION, api_compatible
from mtirl.config import param
from mtirl.settings import AdversarialConfig, GeneratorConfig

__all__ = ["API_VERSION", "api_compatible", "param", "AdversarialConfig", "GeneratorConfig"]
