"""The harness around the simulator: launchers, ``fly`` scoring, campaigns of many runs."""
