"""Progress of a long run on stderr: a tqdm bar on a terminal, else plain lines.

Off a terminal (a script, a pipe, a log file) a bar's carriage returns are noise, and silence
for minutes looks like a hang, so :func:`progress` then writes one line such as
``reproduce: 120/243 tasks (49 %), 1m32s elapsed, ETA 1m36s`` each time another
:data:`LINE_STEP` of the total is done or :data:`LINE_PERIOD_S` seconds have passed since the
last line, whichever comes first, and one at the end.
"""
from __future__ import annotations

import sys
import time

#: a line each time this share of the total is done (off a terminal) ...
LINE_STEP = 0.1
#: ... or after this many seconds without one
LINE_PERIOD_S = 20.0


def _clock(seconds: float) -> str:
    """``75.0`` -> ``1m15s``; ``3700`` -> ``1h01m``."""
    s = int(round(max(seconds, 0.0)))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


class LineProgress:
    """The tqdm calls the long runs use (``update``, ``set_postfix_str``, ``set_postfix``,
    ``write``, ``close``, ``n``, ``total``), written as lines with counts and an ETA."""

    def __init__(self, total: int | None, desc: str, unit: str, *, stream=None,
                 clock=time.monotonic, step: float = LINE_STEP,
                 period_s: float = LINE_PERIOD_S) -> None:
        self.total, self.desc, self.unit, self.n = total, desc, unit, 0
        self._stream, self._clock = stream, clock
        self._step, self._period = step, period_s
        self._t0 = self._last_t = clock()
        self._last_n, self._note, self._closed = 0, "", False

    @property
    def stream(self):
        return sys.stderr if self._stream is None else self._stream

    def line(self) -> str:
        """The current state as one line (counts, share, elapsed, ETA, the last note)."""
        elapsed = self._clock() - self._t0
        text = f"{self.desc}: {self.n}"
        if self.total:
            text += f"/{self.total} {self.unit}s ({100 * self.n / self.total:.0f} %)"
        else:
            text += f" {self.unit}s"
        text += f", {_clock(elapsed)} elapsed"
        if self.total and 0 < self.n < self.total:
            text += f", ETA {_clock(elapsed / self.n * (self.total - self.n))}"
        return text + (f"; {self._note}" if self._note else "")

    def _emit(self) -> None:
        self.stream.write(self.line() + "\n")
        self.stream.flush()
        self._last_t, self._last_n = self._clock(), self.n

    def update(self, n: int = 1) -> None:
        self.n += n
        due_share = bool(self.total) and self.n - self._last_n >= self._step * self.total
        if due_share or self._clock() - self._last_t >= self._period:
            if not (self.total and self.n >= self.total):  # the last line comes from close()
                self._emit()

    def set_postfix_str(self, text: str = "", refresh: bool = False) -> None:
        self._note = text

    def set_postfix(self, **values) -> None:
        self._note = ", ".join(f"{k}={v}" for k, v in values.items())

    def write(self, text: str) -> None:
        self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self.n != self._last_n or self.n == 0:
                self._emit()


def in_notebook() -> bool:
    """Whether this runs in a Jupyter kernel (IPython with a kernel attached)."""
    ipython = sys.modules.get("IPython")
    if ipython is None:
        return False
    try:
        shell = ipython.get_ipython()
    except Exception:  # noqa: BLE001 - an odd IPython is not a notebook
        return False
    return shell is not None and getattr(shell, "kernel", None) is not None


def progress(enabled: bool, total: int | None, desc: str, unit: str, *, leave: bool = True,
             stream=None):
    """A progress reporter on stderr (None when ``enabled`` is False): ``tqdm.auto``'s bar in
    a Jupyter kernel (a widget where ipywidgets is installed), a tqdm bar when stderr is a
    terminal, else a :class:`LineProgress`."""
    if not enabled:
        return None
    if stream is None and in_notebook():
        from tqdm.auto import tqdm as auto_tqdm

        return auto_tqdm(total=total, desc=desc, unit=unit, leave=leave)
    out = sys.stderr if stream is None else stream
    if getattr(out, "isatty", lambda: False)():
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=out, leave=leave,
                    dynamic_ncols=True)
    return LineProgress(total, desc, unit, stream=stream)


def track(iterable, enabled: bool, desc: str, unit: str, total: int | None = None,
          **kw):
    """Yield the items of ``iterable``, reporting each one by :func:`progress`; the reporter
    is closed when the loop ends (also by an exception)."""
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)
    bar = progress(enabled, total, desc, unit, **kw)
    if bar is None:
        yield from iterable
        return
    try:
        for item in iterable:
            yield item
            bar.update(1)
    finally:
        bar.close()


__all__ = ["LINE_PERIOD_S", "LINE_STEP", "LineProgress", "in_notebook", "progress", "track"]
