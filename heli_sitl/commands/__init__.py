"""Sub-commands of the ``heli-sitl`` command line."""
