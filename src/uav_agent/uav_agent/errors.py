"""Typed exceptions of the agent core (pure Python)."""


class AgentConfigError(ValueError):
    """A configuration value that cannot be used; the message names the key and the value."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded: missing, corrupt, or incompatible (message says why)."""


class ObservationTimeout(RuntimeError):
    """An observation of a lock-step step did not arrive in time; ``missing`` names the topics."""

    def __init__(self, message, missing=()):
        """Keep the message and the missing topic names."""
        super().__init__(message)
        self.missing = tuple(missing)
