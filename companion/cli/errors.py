"""Errors the command line prints as one clear line (no traceback)."""


class CliError(Exception):
    """A user error (bad file, bad field, missing input); the message names what is wrong."""
