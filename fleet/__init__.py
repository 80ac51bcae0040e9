"""flexmlfd fleet: clock, launcher, teachers, tasks, metrics and the command line."""

__version__ = "0.1.0"
