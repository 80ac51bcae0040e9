"""The shipped domains' task rules, known only to the simulated teacher, the episode manager and
``evaluate`` (never to lci/ or policy_service/): beacon homing, ball sorting, the playground. Each is
a ``fleet.domains.interface.TaskRules``, named by its domain's declaration (fleet/domains/shipped.py)
and found through that domain's entry point, as a user's own rules are."""
