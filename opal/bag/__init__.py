"""ROS bags as clips: read a rosbag2 (MCAP or sqlite3) or ROS 1 bag, and write a clip as one.

A bag is a rosbag2 folder (with ``metadata.yaml``) or a single ``.mcap``, ``.db3`` or ``.bag``
file. :func:`opal.bag.reader.open_bag` gives an object with the :class:`opal.clip.Clip`
interface, so every command that takes a clip takes a bag; :func:`opal.bag.writer.export_bag`
writes a clip as a bag. The ``rosbags`` library (the ``[ros]`` extra) is imported only there.
"""

from __future__ import annotations

from pathlib import Path

from opal.status import InputError

BAG_SUFFIXES = (".mcap", ".db3", ".bag")
INSTALL = "pip install 'opal-rover[ros]'"


def is_bag(path: str | Path) -> bool:
    """Whether ``path`` is a ROS bag: a folder with metadata.yaml, or a .mcap/.db3/.bag file."""
    path = Path(path)
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.is_file() and path.suffix in BAG_SUFFIXES


def require_rosbags(path: str | Path) -> None:
    """Check that ``rosbags`` can be imported.

    Raises:
        InputError: Naming ``path`` and the install command.
    """
    try:
        import rosbags  # noqa: F401
    except ImportError:
        raise InputError(path, f"reading or writing a ROS bag needs the rosbags library: {INSTALL}") from None
