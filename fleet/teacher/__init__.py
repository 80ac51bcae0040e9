"""Teachers: the simulated teacher (Algorithm 1 with the task's rules) and, later, the web GUI."""
