"""Errors raised by the core for bad configuration or input."""


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the parameter and what is accepted."""
