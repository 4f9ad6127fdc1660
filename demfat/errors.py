"""Exceptions that the command line maps to exit codes (2: bad input, 1: run failure)."""


class DemfatError(Exception):
    """Base class of the errors demfat reports as one line, without a traceback."""


class InputError(DemfatError):
    """Bad user input: a case file, a path or an option. Exit code 2."""


class SingularStiffness(DemfatError):
    """The lattice stiffness is singular: part of the specimen is free to move."""
