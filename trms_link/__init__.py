"""The rig link: the wire protocol and both of its ends, usable without the controller.

- ``trms_link.codec``     the one protocol codec (framing, CRC, messages, incremental deframer)
- ``trms_link.host``      the sans-I/O host side of a session (``HostSession``)
- ``trms_link.device``    the sans-I/O device core: a state machine fed bytes and time
- ``trms_link.fake``      the fake device: the device core with fault-injection switches
- ``trms_link.emulator``  the device-side serving loop and its pty/TCP transports
- ``trms_link.integrator_plant``  a stand-in plant for protocol tests

Nothing here imports ``hil`` (the controller, the run loop, the configs): ``hil`` imports this.
The standard library is all it needs (the ``cobs`` C extension speeds framing where present).
"""
