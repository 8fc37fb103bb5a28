"""Progress bars on stderr for long work: the one implementation, for the CLI and the
benchmarks.

Library code (vifs_sym, ocp, the studies in analysis) reports progress only through an
optional callback, progress(done, total=None, note=None), and knows nothing of bars; a
ProgressBar is such a callback. total None is work whose length is not known ahead (IPOPT
iterations); note names the stage now running.
"""

from __future__ import annotations

import contextlib
import sys


class ProgressBar:
    """A tqdm bar on stderr as a progress callback, bar(done, total=None, note=None). It
    closes itself when done reaches total; close() ends it earlier (on an error, or for work
    of unknown length), so that no bar is left on the screen."""

    def __init__(self, what: str, unit: str = "it"):
        self.what, self.unit, self.bar = what, unit, None

    @classmethod
    def on_terminal(cls, what: str, unit: str = "it") -> ProgressBar | None:
        """A bar when stderr is a terminal, else None (no reporting at all)."""
        return cls(what, unit) if sys.stderr.isatty() else None

    def __call__(self, done: int, total: int | None = None, note: str | None = None):
        from tqdm import tqdm

        if self.bar is None:
            self.bar = tqdm(total=total, desc=self.what, unit=self.unit, leave=False,
                            file=sys.stderr, dynamic_ncols=True)
        if total != self.bar.total:
            self.bar.total = total
        self.bar.n = done
        if note is not None:
            self.bar.set_postfix_str(note, refresh=False)
        self.bar.refresh()
        if total is not None and done >= total:
            self.close()

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def closing(bar: ProgressBar | None):
    """A context that closes the bar (or does nothing for None) when the work ends, error or
    not."""
    return contextlib.closing(bar) if bar is not None else contextlib.nullcontext()
