"""Errors the user can act on: the CLI prints their message and exits 2, without a traceback."""


class WorkbenchError(Exception):
    """Bad input or an unusable environment, with a message that says what to do."""


class PresetError(WorkbenchError):
    """A preset value is wrong: the message names the file, the dotted key, the value and what is allowed."""

    def __init__(self, source: str, key: str, value, allowed: str):
        self.source, self.key, self.value, self.allowed = source, key, value, allowed
        shown = repr(value) if not isinstance(value, str) else f"'{value}'"
        if len(shown) > 80:
            shown = shown[:77] + "..."
        super().__init__(f"{source}: {key} = {shown}: {allowed}")


class SimulationError(WorkbenchError):
    """The simulation became unphysical (blow-up guard) or could not go on."""
