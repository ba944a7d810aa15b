"""mtirl: a plugin-based benchmark suite for multitask inverse reinforcement learning."""

from mtirl.api import API_VERSION

__version__ = "0.1.0"
__all__ = ["API_VERSION", "__version__"]
