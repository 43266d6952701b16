"""Device side and wire side of the rig link.

- ``drivers.codec``     the one protocol codec (framing, CRC, messages, incremental deframer)
- ``drivers.device``    the sans-I/O device core: a state machine fed bytes and time
- ``drivers.emulator``  the plant emulator device and its pty/TCP transports (``hil emulate``)
- ``drivers.fake``      the fake device: the device core with fault-injection switches

Everything here shares ``drivers.codec``; the host side (``hil``) uses the same codec.
"""
