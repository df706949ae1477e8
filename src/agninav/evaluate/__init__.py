"""Closed-loop evaluation: held-out routes, trials of perception + planner in MuJoCo, the benchmark tables."""
