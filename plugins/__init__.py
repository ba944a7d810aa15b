"""mtirl's built-in algorithms (installed as ``mtirl_plugins``)."""
