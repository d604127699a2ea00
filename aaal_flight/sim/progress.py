"""Progress on stderr through tqdm: silent when stderr is not a terminal (CI, pipes, --json
captured by a script), so it never mixes with what a command prints on stdout."""

from __future__ import annotations

import sys
import threading

from tqdm import tqdm


def landing_bar(total: int, desc: str | None = None) -> tqdm:
    """A bar counting landings (``aaal grid``)."""
    return tqdm(total=total, unit="landing", desc=desc, file=sys.stderr, disable=None,
                dynamic_ncols=True)


class FractionBar:
    """One bar over ``parts`` searches that each report a fraction done (``aaal sweep``: one
    part; ``aaal table``: one per row, rows running at once). Safe to call from threads."""

    def __init__(self, parts: int, desc: str | None = None) -> None:
        self._lock = threading.Lock()
        self._frac = [0.0] * parts
        self._bar = tqdm(total=100 * parts, unit="%", desc=desc, file=sys.stderr, disable=None,
                         dynamic_ncols=True, bar_format="{l_bar}{bar}| {elapsed} {postfix}")

    def part(self, i: int):
        """The ``progress(frac, text)`` callback of part ``i``."""
        def show(frac: float, text: str) -> None:
            with self._lock:
                self._frac[i] = max(self._frac[i], min(1.0, frac))
                self._bar.n = round(100 * sum(self._frac))
                done = sum(f >= 1.0 for f in self._frac)
                head = f"{done}/{len(self._frac)} done: " if len(self._frac) > 1 else ""
                self._bar.set_postfix_str(f"{head}{text}", refresh=True)
        return show

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> FractionBar:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
