"""The progress bar the long commands show (tqdm on stderr)."""

from __future__ import annotations

from tqdm import tqdm


def progress_bar(desc: str, quiet: bool = False, unit: str = "frame"):
    """A tqdm bar and the (done, total) callback that drives it; use the bar as a context manager."""
    bar = tqdm(desc=desc, unit=unit, disable=quiet, leave=False)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    return bar, progress
