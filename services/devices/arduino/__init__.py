"""Arduino buttons box: the sketch (``sketch/``), its line protocol codec (``protocol``), the serial driver
(``driver``, no Zenoh) and a pty emulator of the sketch (``emulator``)."""
