"""The training application: the job, its run directory, its results (thin CLIs call in here)."""
