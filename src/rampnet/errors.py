"""Errors raised for bad input: each names the field, the value and what is allowed.

Text a user gave (a value, a CSV header, a file's first line) is quoted in a message only
shortened (:func:`shorten`): a 40 000-comma header is never echoed whole.
"""
from __future__ import annotations

#: most characters of one quoted value in a message
QUOTE_MAX = 200
#: most characters of a whole error message
MESSAGE_MAX = 2000


def shorten(text, limit: int = QUOTE_MAX) -> str:
    """``text`` (str() of anything) cut to ``limit`` characters, saying how long it was."""
    text = str(text)
    if len(text) <= limit:
        return text
    tail = f"... ({len(text)} characters)"
    return text[:max(limit - len(tail), 0)] + tail


#: most elements of an array turned into a list for a message (more: its shape and dtype)
PLAIN_ITEMS_MAX = 64


def plain(value):
    """``value`` as plain Python for a message: NumPy scalars as Python numbers
    (``np.float64(0.5)`` -> ``0.5``, ``np.True_`` -> ``True``), small arrays as lists, inside
    tuples, lists and dicts too; anything else unchanged. (NumPy 2 reprs its scalars with their
    type, which a user should not read in an error.)"""
    module = type(value).__module__ or ""
    if module == "numpy" or module.startswith("numpy."):
        size = getattr(value, "size", 1)
        if hasattr(value, "tolist") and size <= PLAIN_ITEMS_MAX:
            return value.tolist()
        if hasattr(value, "shape"):
            return f"<array of shape {tuple(value.shape)}, {value.dtype}>"
        return value
    if isinstance(value, tuple):
        return tuple(plain(v) for v in value)
    if isinstance(value, list):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {plain(k): plain(v) for k, v in value.items()}
    return value


class RampnetError(Exception):
    """Base class of the errors a user can cause (the CLI turns them into exit code 2); its
    message is at most :data:`MESSAGE_MAX` characters."""

    def __init__(self, *args) -> None:
        if args and isinstance(args[0], str):
            args = (shorten(args[0], MESSAGE_MAX),) + args[1:]
        super().__init__(*args)


class ConfigError(RampnetError, ValueError):
    """A setting outside its allowed range."""

    def __init__(self, field: str, value, allowed: str) -> None:
        self.field, self.value, self.allowed = field, value, allowed
        super().__init__(f"{shorten(field)} = {shorten(repr(plain(value)))} is not allowed: "
                         f"expected {shorten(allowed, MESSAGE_MAX // 2)}")


class ShapeError(RampnetError, ValueError):
    """An array of the wrong shape passed to the Python API."""

    def __init__(self, name: str, shape, expected: str) -> None:
        self.field, self.value, self.allowed = name, shape, expected
        super().__init__(f"{shorten(name)} has shape {tuple(shape)}; expected {expected}")


class UserCodeError(RampnetError):
    """The user's own code (a plant factory, a trajectory given as an import spec) raised:
    reported as theirs, with the spec and the exception, never as an internal error."""

    def __init__(self, what: str, spec: str, exc: BaseException) -> None:
        self.what, self.spec, self.exc = what, spec, exc
        super().__init__(f"your {what} {shorten(spec)} raised {type(exc).__name__}: "
                         f"{shorten(exc, MESSAGE_MAX // 2)}")


class InfeasibleReferenceError(RampnetError):
    """A reference the airframe cannot fly (thrust beyond the rotors' limits)."""


class ModelFileError(RampnetError):
    """A model or dataset file that is corrupt, unsafe or made for another setup."""


#: stop reasons of a training that ended by its own stop rule; anything else ("interrupted",
#: "non_finite", no improving epoch) is a failure: never saved under the asked name, never ok
NORMAL_STOPS = ("max_epochs", "early_stopping", "converged", "time_budget")
#: a training that ends at ``max_epochs`` with its best validation epoch among this last
#: share of its epochs was still improving: not converged, and said so (learning.loop)
STILL_IMPROVING_TAIL = 0.1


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


#: the longest flight (``rampnet fly --duration``, a grid's ``duration``), s: one hour at the
#: default 500 Hz plant is a 190 MB log; 1e9 s asked for 745 GiB before failing
FLIGHT_DURATION_MAX = 3600.0
#: most torch / BLAS threads of one training or task (``--threads``)
THREADS_MAX = 256


def check_threads(name: str, value) -> int | None:
    """``value`` as a thread count: None or an integer in [1, THREADS_MAX], else a
    ConfigError naming ``name``."""
    import numbers

    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not (
            1 <= value <= THREADS_MAX):
        raise ConfigError(name, value, f"None or an integer thread count in [1, {THREADS_MAX}]")
    return int(value)


#: the largest network of a trainer or a timing (widths x layers): 16 layers of 2048 are
#: 67 M weights, 0.5 GB in float64; 100000 x 100000 asked for 80 GB before failing
HIDDEN_WIDTH_MAX = 2048
HIDDEN_LAYERS_MAX = 16
#: the most training points of one run (|P| + |D|, or samples): full-batch training holds
#: every point's activations (paper 5000)
POINTS_MAX = 200_000
#: the most epochs / evaluations a training config may ask for
EPOCHS_MAX = 1_000_000
#: the fewest transitions any trainer fits (its |D| after the validation split): ``train
#: knode --set n_data=1`` fitted a network to one transition, status ok. The planned fits use
#: >= 200 (quick) and 294 (full, |D|/|P| = 1/16); the smallest fit of the tests is 10
TRAIN_DATA_MIN = 10


def check_fit_size(n: int, field: str, what: str) -> None:
    """A ConfigError naming ``field`` when a trainer would fit ``n`` < :data:`TRAIN_DATA_MIN`
    transitions (``what``: where the ``n`` comes from)."""
    if n < TRAIN_DATA_MIN:
        raise ConfigError(field, n, f"at least {TRAIN_DATA_MIN} training transitions ({what}; "
                                    f"fewer fit any network exactly and say nothing)")


def check_hidden(name: str, hidden) -> tuple[int, ...]:
    """``hidden`` as layer widths: 1 to HIDDEN_LAYERS_MAX integers in [1, HIDDEN_WIDTH_MAX]
    (checked before any weight is allocated), else a ConfigError naming ``name``."""
    import numbers

    try:
        widths = tuple(hidden)
    except TypeError:
        widths = ()
    if not (1 <= len(widths) <= HIDDEN_LAYERS_MAX) or not all(
            isinstance(h, numbers.Integral) and not isinstance(h, bool)
            and 1 <= h <= HIDDEN_WIDTH_MAX for h in widths):
        raise ConfigError(name, hidden, f"1 to {HIDDEN_LAYERS_MAX} layer widths, each an "
                                        f"integer in [1, {HIDDEN_WIDTH_MAX}]")
    return tuple(int(h) for h in widths)


def same_step(a: float, b: float) -> bool:
    """Two time steps (s) are one: equal to 1e-9 relative. The one rule wherever a step is
    compared (a model file's T, a network's, the MPC's horizon / N): float64 sums of a
    horizon / N and a recorded T differ in their last digits, any real mismatch is orders
    larger."""
    a, b = float(a), float(b)
    return abs(a - b) <= 1e-9 * max(abs(a), abs(b))

