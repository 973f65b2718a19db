"""Campaigns: thousands of flights, diagnoses or identifications on a Dask cluster.

``spec`` reads and validates a campaign file (TOML) and expands its axes into runs, each with a
stable id; ``runner`` executes one run on a worker (the project's own commands as subprocesses,
under ``guard``'s time limit); ``table`` records one row per run as it finishes; ``engine`` drives
a Dask cluster (a local one by default) with progress, faults and resume; ``report`` writes the
summary HTML. docs/campaigns.md describes the file, the table and the report.
"""
