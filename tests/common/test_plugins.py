"""The one registry of things chosen by name."""
from __future__ import annotations

import pytest

from common.plugins import Registry, UnknownName


def test_register_by_decorator_and_by_path():
    reg: Registry = Registry("kinematic model")

    @reg.register("diff_drive")
    class DiffDrive:
        pass

    reg.add("error", "common.plugins:UnknownName")
    assert reg.get("diff_drive") is DiffDrive
    assert reg.get("error") is UnknownName  # imported on first use
    assert reg.names() == ["diff_drive", "error"] and "error" in reg and "legs" not in reg


def test_unknown_name_lists_the_known_ones():
    reg: Registry = Registry("--driver")
    reg.add("sim-create", "x:y")
    with pytest.raises(UnknownName, match=r"unknown --driver 'legs'; known: sim-create"):
        reg.get("legs")


def test_a_name_registered_twice_is_an_error():
    reg: Registry = Registry("--algorithm")
    reg.add("dancer", "a:b")
    with pytest.raises(ValueError, match="registered twice"):
        reg.add("dancer", "c:d")


def test_iterating_gives_the_names_and_a_removed_name_is_gone():
    reg: Registry = Registry("--source", entries={"replay": "a:b", "aruco": "c:d"})
    assert list(reg) == ["aruco", "replay"]
    reg.remove("aruco")
    assert list(reg) == ["replay"] and "aruco" not in reg
