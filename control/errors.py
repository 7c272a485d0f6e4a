"""The one error type a user can cause and fix (bad file, bad flag, missing model or device).

The CLI prints its message as one line and exits with code 2; anything else is a bug and keeps
its traceback. Modules subclass it to say which concern failed.
"""


class UserError(Exception):
    """A problem in the user's input or environment; the message names it and what to do."""
