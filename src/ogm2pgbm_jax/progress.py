"""Progress of long commands, on a terminal and in a log file alike.

On a terminal :class:`Progress` draws a tqdm bar.  When stderr is not a terminal (a log file,
a batch job, a pipe) it writes a plain line instead, ``label: done/total unit (pct %),
elapsed 1m05s, ETA 3m10s[, note]``, whenever the work advances by a step and the last line is
at least ``every`` seconds old, and from a background timer at least every ``every`` seconds
while one step runs long (a jitted call that takes minutes), plus a last line at the end
(unless the job failed before its first line).
``enabled=False`` (the commands' ``--no-progress``) writes nothing.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import IO, Any

#: Seconds between two progress lines when stderr is not a terminal.
EVERY_S = 30.0


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


class Progress:
    """A progress report for ``total`` units of work (``update``, ``note``, ``close``; also a
    context manager).

    Args:
        total: units of work (> 0; seconds of sensor data, runs, ...).
        label: what is running, the start of every line.
        unit: the units' name in the lines.
        enabled: False writes nothing; None = on.
        every: seconds between plain lines (default :data:`EVERY_S`).
        file: where to write (default ``sys.stderr``).
        bar: True = tqdm bar, False = plain lines, None = bar on a terminal only.
    """

    def __init__(self, total: float, label: str, unit: str = "", *, enabled: bool | None = True,
                 every: float | None = None, file: IO[str] | None = None,
                 bar: bool | None = None) -> None:
        self.total = float(total) if total and total > 0 else 1.0
        self.label, self.unit = label, unit
        self.file = file if file is not None else sys.stderr
        self.every = EVERY_S if every is None else max(float(every), 0.01)
        self.enabled = enabled is not False
        self.done = 0.0
        self._note = ""
        self._t0 = time.monotonic()
        self._last = self._t0
        self._written = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._bar: Any = None
        self._thread: threading.Thread | None = None
        if not self.enabled:
            return
        is_tty = bool(getattr(self.file, "isatty", lambda: False)())
        if bar if bar is not None else is_tty:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=label, unit=unit or "it", file=self.file,
                             bar_format="{desc} {bar} {percentage:3.0f}% [{elapsed}<{remaining}]"
                                        " {postfix}")
        else:
            self._thread = threading.Thread(target=self._beat, name="progress", daemon=True)
            self._thread.start()

    # ------------------------------------------------------------------
    def line(self) -> str:
        """The current plain progress line."""
        elapsed = time.monotonic() - self._t0
        frac = min(self.done / self.total, 1.0)
        eta = f"ETA {_clock(elapsed * (1 - frac) / frac)}" if frac > 0 else "ETA unknown"
        unit = f" {self.unit}" if self.unit else ""
        fmt = (lambda v: f"{v:.0f}") if float(self.total).is_integer() else (lambda v: f"{v:.1f}")
        count = ("" if self.unit == "%" else f"{fmt(self.done)}/{fmt(self.total)}{unit} ")
        text = (f"{self.label}: {count}{'(' if count else ''}{100 * frac:.0f} %"
                f"{')' if count else ''}, elapsed {_clock(elapsed)}, "
                f"{eta if frac < 1 else 'done'}")
        return text + (f", {self._note}" if self._note else "")

    def _write(self) -> None:
        self._last = time.monotonic()
        self._written = True
        print(self.line(), file=self.file, flush=True)

    def _beat(self) -> None:
        while not self._stop.wait(min(self.every, 1.0)):
            with self._lock:
                if time.monotonic() - self._last >= self.every:
                    self._write()

    # ------------------------------------------------------------------
    def update(self, n: float = 1.0) -> None:
        """``n`` more units done."""
        if not self.enabled:
            return
        with self._lock:
            self.done += n
            if self._bar is not None:
                self._bar.update(n)
            elif time.monotonic() - self._last >= self.every:
                self._write()

    def note(self, text: str) -> None:
        """What runs now (shown after the numbers)."""
        with self._lock:
            self._note = text
            if self._bar is not None:
                self._bar.set_postfix_str(text)

    def close(self) -> None:
        """Stop the timer and write the last line (plain mode): always when the work is done,
        else only after earlier lines (a job that fails at once stays silent)."""
        if not self.enabled or self._stop.is_set():
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        with self._lock:
            if self._bar is not None:
                self._bar.close()
            elif self._written or self.done >= self.total:
                self._note = ""
                self._write()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
