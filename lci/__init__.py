"""Learning Control Interface: one per robot. Confident Execution, Corrective Demonstration, the five
execution modes, undo, and the robot's demonstration log. Robot- and task-independent."""
