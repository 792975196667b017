"""The few error types of eva_ros, one per kind of failure.

Messages name the offending value, e.g. ``unknown encoding 'evt4'``.
"""


class EvaError(Exception):
    """Base of every error eva_ros raises on purpose (user or data errors)."""


class DecodeError(EvaError):
    """An event or image payload cannot be decoded (bad encoding, size, layout)."""


class WindowError(EvaError):
    """Windowing or synchronization got input it cannot place (bad time, geometry)."""


class BagError(EvaError):
    """A bag cannot be read or written (missing, corrupt, unknown storage)."""


class ModelLoadError(EvaError):
    """A checkpoint or ONNX file is missing, corrupt or does not match the config."""


class ConfigError(EvaError):
    """A parameter or command-line value is out of range or inconsistent."""


USER_ERROR = 2
"""Exit code of every command for an EvaError (bad argument, missing or corrupt input),
the code argparse uses for a bad command line; 1 is left for failures of the work."""


def user_error(prog: str, exc: Exception) -> int:
    """Print ``prog: message`` on stderr (one line) and return USER_ERROR."""
    import sys

    print(f'{prog}: {exc}', file=sys.stderr)
    return USER_ERROR
