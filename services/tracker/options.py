"""The option every tracker source takes."""
from __future__ import annotations

from dataclasses import dataclass

from common.config import CommonOptions, option


@dataclass
class TrackerOptions(CommonOptions):
    """``sbd run tracker --source NAME``: ``source`` holds the name the class was chosen by, its key in
    ``sbd/registry.py`` (the one place a source is named); each source reports it as status ``source``."""

    source: str = option("", "tracker source (sbd run fills it with the name --source chose the class by)")
