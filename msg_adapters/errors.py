"""The one error type every adapter raises on bad input."""


class AdapterError(ValueError):
    """A message that cannot be converted. ``field`` names the offending field."""

    def __init__(self, field: str, problem: str):
        super().__init__(f"{field}: {problem}")
        self.field = field
        self.problem = problem
