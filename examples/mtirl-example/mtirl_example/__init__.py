"""An example mtirl plugin package, written against ``mtirl.plugin`` only."""
