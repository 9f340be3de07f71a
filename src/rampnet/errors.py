"""Errors raised for bad input: each names the field, the value and what is allowed."""
from __future__ import annotations


class RampnetError(Exception):
    """Base class of the errors a user can cause (the CLI turns them into exit code 2)."""


class ConfigError(RampnetError, ValueError):
    """A setting outside its allowed range."""

    def __init__(self, field: str, value, allowed: str) -> None:
        self.field, self.value, self.allowed = field, value, allowed
        super().__init__(f"{field} = {value!r} is not allowed: expected {allowed}")


class ShapeError(RampnetError, ValueError):
    """An array of the wrong shape passed to the Python API."""

    def __init__(self, name: str, shape, expected: str) -> None:
        self.field, self.value, self.allowed = name, shape, expected
        super().__init__(f"{name} has shape {tuple(shape)}; expected {expected}")


class InfeasibleReferenceError(RampnetError):
    """A reference the airframe cannot fly (thrust beyond the rotors' limits)."""


class ModelFileError(RampnetError):
    """A model or dataset file that is corrupt, unsafe or made for another setup."""


#: stop reasons of a training that ended by its own stop rule; anything else ("interrupted",
#: "non_finite", no improving epoch) is a failure: never saved under the asked name, never ok
NORMAL_STOPS = ("max_epochs", "early_stopping", "converged", "time_budget")


class TrainingIncomplete(RampnetError):
    """A training that did not end by its stop rule (interrupted by a signal, non-finite
    loss, no epoch that improved the validation loss). ``reason`` is the trainer's stop
    reason, ``signum`` the signal that interrupted it (or None), ``partial_path`` the file
    its best weights were saved to under a name that says so (or None)."""

    def __init__(self, reason: str, message: str, signum: int | None = None,
                 partial_path=None) -> None:
        self.reason, self.signum, self.partial_path = reason, signum, partial_path
        super().__init__(message)


#: largest seed accepted anywhere (derived seeds, seed + offset, stay below 2**32, the bound
#: of scikit-learn's and NumPy's legacy generators; torch takes 64 bits)
SEED_MAX = 2**31 - 1


def check_seed(name: str, value) -> int:
    """``value`` as a seed: an integer in [0, SEED_MAX], else a ConfigError naming ``name``."""
    import numbers

    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not (
            0 <= value <= SEED_MAX):
        raise ConfigError(name, value, f"an integer seed in [0, {SEED_MAX}]")
    return int(value)
