"""The progress bar the long commands show (tqdm on stderr)."""

from __future__ import annotations

from tqdm import tqdm


class LazyBar:
    """A tqdm bar made at the first progress call, when the total is known.

    A tqdm bar made at the first progress call, when the total is known, so it never shows
    an empty ``0frame [00:00, ?frame/s]``. A context manager (closes the bar).
    """

    def __init__(self, desc: str, quiet: bool, unit: str) -> None:
        self.desc, self.quiet, self.unit = desc, quiet, unit
        self.bar: tqdm | None = None

    def __call__(self, done: int, total: int) -> None:
        """Show ``done`` of ``total``."""
        if self.bar is None:
            self.bar = tqdm(desc=self.desc, unit=self.unit, total=total, disable=self.quiet, leave=False)
        self.bar.total = total
        self.bar.update(done - self.bar.n)

    def __enter__(self) -> LazyBar:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()


def progress_bar(desc: str, quiet: bool = False, unit: str = "frame"):
    """A bar and the (done, total) callback that drives it; use the bar as a context manager."""
    bar = LazyBar(desc, quiet, unit)
    return bar, bar
