"""Errors the CLI turns into one located line and exit code 2."""


class InputError(Exception):
    """Bad input: a recipe, a file or an argument.

    The message is always ``<file>: <place>: <what is wrong>`` so a user or CI log
    points straight at the problem; the CLI prints it and exits with 2.
    """

    def __init__(self, source, place: str | None, message: str):
        self.source = str(source)
        self.place = place
        self.message = message
        text = f"{self.source}: {place}: {message}" if place else f"{self.source}: {message}"
        super().__init__(text)
