"""Typed errors of the bag package; every message names the file, topic or type at fault."""


class BagError(Exception):
    """Base class of every error raised by :mod:`uav_bag`."""


class BagNotFoundError(BagError, FileNotFoundError):
    """The bag file or directory does not exist."""


class CorruptBagError(BagError, ValueError):
    """The file is not an MCAP file, or its records cannot be parsed."""


class DefinitionNotFoundError(BagError, LookupError):
    """No ``.msg`` definition for a message type could be found under the ament prefixes."""


class BagWriteError(BagError, RuntimeError):
    """A message could not be written (unknown topic, closed writer, bad timestamp)."""
