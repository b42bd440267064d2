"""The experiment harness: the paper's Table 1 on the simulated rig, and disturbance runs.

It sits on the simulator's side of the line: it prepares each trial's rig, reads truth to
score, and runs the very same supervisor, drivers and controllers as ``graspd serve``.
"""
