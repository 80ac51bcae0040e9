"""The policy service: individual or common CBA policies behind Zenoh queryables.

Robot- and task-independent: it knows feature ranges and action names from the config, nothing else.
"""
