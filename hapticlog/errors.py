"""The one exception type hapticlog raises for bad user input; the CLI prints its message alone."""


class HapticlogError(Exception):
    """A problem with the user's input (a dataset, a file, an argument), stated in one sentence."""
