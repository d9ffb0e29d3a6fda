"""A user's own plant and controller, outside the package, loaded as ``module:Class``."""
