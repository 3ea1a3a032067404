"""The error types a user can cause, kept free of heavy imports (the CLI prints them as one line)."""


class InputError(ValueError):
    """Bad user input (a file, an image, a config value). The CLI prints it as one line."""
