"""A third-party plugin package written from docs/PLUGINS.md alone (its public-base recipe)."""
