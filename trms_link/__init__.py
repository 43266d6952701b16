"""The rig link: the wire protocol and both of its ends, usable without the controller.

- ``trms_link.messages``  the message table: codes, bits, records, specs, the schema hash
- ``trms_link.framing``   the frame wire format: COBS, CRC-32, the size limits
- ``trms_link.seq``       u16 sequence-number arithmetic across wrap-around
- ``trms_link.codec``     records to wire bytes and back, the incremental deframer; it
                          re-exports the three above (one import for the whole protocol)
- ``trms_link.host``      the sans-I/O host side of a session (``HostSession``)
- ``trms_link.device``    the sans-I/O device core: a state machine fed bytes and time
- ``trms_link.fake``      the fake device: the device core with fault-injection switches
- ``trms_link.emulator``  the device-side serving loop and its pty/TCP transports
- ``trms_link.integrator_plant``  a stand-in plant for protocol tests

Nothing here imports ``hil`` (the controller, the run loop, the configs): ``hil`` imports this.
The standard library is all it needs (the ``cobs`` C extension speeds framing where present).
"""
