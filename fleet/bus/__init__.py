"""The one place that knows Zenoh: key expressions, session configs, message schemas, node shell.

`lci/` and `policy_service/` use this package; it imports nothing from `sim/` or any task.
"""
