"""Running the SITL and the autopilot from outside: launchers (``launch``), a minimal client of the
SITL link for tests, benchmarks and tools (``client``), and campaigns of many runs on a Dask cluster
(``campaign``)."""
