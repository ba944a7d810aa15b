"""mtirl's built-in task suites (installed as ``mtirl_tasks``)."""
