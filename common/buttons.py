"""The teaching buttons, by the names they have on the wire (``device/<dev>/button`` messages, docs/DEVICES.md §4);
a button's light has the button's name. The button service's state machine and the dashboard's on-screen buttons
both use these names."""
from __future__ import annotations

TRAINING = "training"  # toggles record/play
RESET = "reset"  # hold to reset
APPROVE = "approve"
DISAPPROVE = "disapprove"
ACTIONS: tuple[str, ...] = ("happy", "sad")  # buttons that emit `action` events named after them
BUTTONS: tuple[str, ...] = (TRAINING, RESET, APPROVE, DISAPPROVE, *ACTIONS)  # every button, in panel order
UNDO_CHORD: tuple[str, str] = (APPROVE, DISAPPROVE)  # pressed together: undo
