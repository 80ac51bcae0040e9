"""Experiments: the papers' scalability study and the common-policy comparison, and variants beyond
them (selection functions, staggered start, boolean 'beacon full' features, a person-like teacher).

- ``runner``: plan the runs, run them in parallel as separate processes, resume, load the summaries
- ``aggregate``: pure functions on plain data (mean/spread, linear fit, R², grouping, the papers' numbers)
- ``plots``: the figures (matplotlib)
- ``report``: OUT/report.md
- ``study``: one experiment from plan to report
"""
