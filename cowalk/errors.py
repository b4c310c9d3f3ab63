"""The domain package's exception root."""


class CowalkError(Exception):
    """Base of every error the domain package raises."""


class ParameterError(CowalkError, ValueError):
    """A physical parameter is outside the range where the model means anything."""


class DataError(CowalkError):
    """A packaged or supplied data table is missing, truncated or malformed."""
