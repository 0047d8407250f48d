"""``hapticflow eval --sweep``: every (setting, session, strategy, mode) a task, on this machine's
worker pool or a Ray cluster, each result kept in a store so a stopped sweep resumes (``run.py``)."""
