"""Sub-commands of the ``tsymp`` CLI (see :mod:`planners.cli`)."""
