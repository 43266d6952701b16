"""The host runtime: transports, backends chosen by URL, and the fixed-rate run loop.

- ``hil.runtime.transport``  byte pipes: a pyserial port (device, pty, ``socket://``) or an
  in-process device core (emulator or fake device) on a virtual or wall clock
- ``hil.runtime.backends``   ``open_backend(url, cfg)``: the one factory keyed on a URL
- ``hil.runtime.runner``     the session lifecycle and the per-tick loop, with every way out
  leading to 0 V and a disarmed device
"""
