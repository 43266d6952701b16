"""Sub-commands of ``hil``; each module has ``add_parser`` and ``run``."""
