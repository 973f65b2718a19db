"""Running the SITL and the autopilot from outside: launchers (``launch``) and a minimal client of the
SITL link for tests, benchmarks and tools (``client``)."""
