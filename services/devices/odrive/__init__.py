"""ODrive motor drives over CAN (CANSimple): a pure codec (``cansimple``), a python-can driver (``driver``), a
fake ODrive node for tests and for running without hardware (``fake_node``), and the device service.

No Zenoh here except in ``service``.
"""
